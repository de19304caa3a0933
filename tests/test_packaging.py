"""The package as a user installs it: a wheel, outside the checkout, with its RL Zoo configs inside."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory) -> Path:
    """sb3-dyna built as a wheel from a copy of the sources and installed into a folder of its own (no deps: the
    test environment has them); the folder goes first on PYTHONPATH, ahead of the editable checkout."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"
    source.mkdir()
    for name in ("setup.cfg", "pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    shutil.copytree(ROOT / "sb3_dyna", source / "sb3_dyna", ignore=shutil.ignore_patterns("__pycache__"))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", str(source), "-w", str(tmp / "dist")], check=True)
    wheel = next((tmp / "dist").glob("sb3_dyna-*.whl"))
    subprocess.run([*pip, "install", "--no-deps", "--target", str(tmp / "site"), str(wheel)], check=True)
    return tmp / "site"


def run_installed(site: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_wheel_ships_the_zoo_configs_and_trains_without_conf(installed_wheel, tmp_path):
    where = run_installed(installed_wheel, tmp_path, "-c", "import sb3_dyna.zoo as z; print(z.__file__); print(z.DEFAULT_CONFIG.exists())")
    assert where.returncode == 0, where.stderr
    path, exists = where.stdout.split()
    assert Path(path).is_relative_to(installed_wheel) and exists == "True"  # the wheel's own module and configs
    trained = run_installed(
        installed_wheel,
        tmp_path,
        str(installed_wheel / "bin" / "sb3-dyna"),
        "train",
        "--algo",
        "dyna_dqn",
        "--env",
        "CartPole-v1",
        "-n",
        "1200",
        "-f",
        "logs",
    )
    assert trained.returncode == 0, trained.stderr[-2000:]
    assert (tmp_path / "logs" / "dyna_dqn" / "CartPole-v1_1" / "CartPole-v1.zip").exists()


@pytest.mark.slow
def test_an_id_without_an_entry_gets_one_line_naming_the_entries(installed_wheel, tmp_path):
    failed = run_installed(
        installed_wheel, tmp_path, "-m", "sb3_dyna.zoo", "train", "--algo", "dyna_dqn", "--env", "MountainCar-v0", "-n", "100"
    )
    assert failed.returncode != 0
    assert "Traceback" not in failed.stderr
    assert "has no entry for --env MountainCar-v0" in failed.stderr and "CartPole-v1" in failed.stderr
    assert len(failed.stderr.strip().splitlines()) == 1
