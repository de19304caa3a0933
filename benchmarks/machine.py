"""What every benchmark result file records about where it ran: the machine, the library versions, the commit."""

import os
import platform
import subprocess
import sys
from pathlib import Path

import psutil
import stable_baselines3
import torch as th

ROOT = Path(__file__).resolve().parent.parent
# Benchmarks run the package of the checkout they sit in. The editable install resolves `import sb3_dyna` to the
# checkout it was installed from, so a run started in a git worktree sharing that venv ran the main checkout's code
# (with its uncommitted edits) under the worktree's commit. Every benchmark imports this module before sb3_dyna.
sys.path.insert(0, str(ROOT))


def describe_machine() -> dict:
    """CPU model, cores, memory, torch threads and the versions that decide the numbers."""
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), platform.machine())
    gpu = th.cuda.get_device_name(0) if th.cuda.is_available() else None
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "ram_gb": round(psutil.virtual_memory().total / 1e9, 1),
        "gpu": gpu,
        "torch_threads": th.get_num_threads(),
        "torch": th.__version__,
        "sb3": stable_baselines3.__version__,
        "python": platform.python_version(),
    }


def machines_line(runs: list[dict]) -> str:
    """The machines a table's runs ran on, each with its run count (a grid can span sessions and machines)."""
    counts: dict[str, int] = {}
    for run in runs:
        m = run.get("machine", {})
        name = f"{m.get('cores')}-core {m.get('cpu')}" + (f" + {m['gpu']}" if m.get("gpu") else "")
        name += f", torch {m.get('torch')} ({m.get('torch_threads')} thread{'s' if m.get('torch_threads') != 1 else ''})"
        counts[name] = counts.get(name, 0) + 1
    return "; ".join(f"{name}: {n} run{'s' if n != 1 else ''}" for name, n in sorted(counts.items(), key=lambda item: -item[1]))


def commit() -> str:
    """Short commit of the checkout, marked ``+dirty`` when the package, the configs or the benchmark scripts have uncommitted changes."""
    package = sys.modules.get("sb3_dyna")
    if package is not None and Path(package.__file__).resolve().parent.parent != ROOT:
        raise RuntimeError(f"sb3_dyna was imported from {package.__file__}, not from this checkout ({ROOT}): the commit would be wrong")
    result = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    # the package, the configs and the benchmark scripts decide what a run computes (result files do not)
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "sb3_dyna", "zoo_configs", "benchmarks/*.py"], cwd=ROOT, capture_output=True, text=True
    ).stdout
    return result.stdout.strip() + ("+dirty" if dirty.strip() else "")


def provenance() -> dict:
    """What a finished result file records about its run: the machine, the commit and the command line."""
    return {"machine": describe_machine(), "commit": commit(), "command": " ".join([sys.executable, *sys.argv]), "finished": True}
