"""The documentation says what the code does: logged metrics, generated pages, links, the README's size."""

import dataclasses
import re
from pathlib import Path

import numpy as np

from docs.generate import PAGES
from sb3_dyna import DynaDQN
from tests.conftest import FAST_DYNA

ROOT = Path(__file__).resolve().parent.parent


def test_every_metric_the_package_logs_is_documented():
    source = "\n".join(path.read_text() for path in (ROOT / "sb3_dyna").glob("*.py"))
    logged = set(re.findall(r'logger\.record\(\s*"([a-z]+/[a-z_]+)"', source))
    # the two f-string families: dyna/{side}_rewarded_fraction and dyna/{side}_terminal_fraction
    logged |= {f"dyna/{side}_{event}_fraction" for side in ("imagined", "recent") for event in ("rewarded", "terminal")}
    # and what a training round of G and D reports (DynaDQN logs each key under dyna/), from a real round
    model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, **{**FAST_DYNA, "model_kwargs": {"predict_termination": True}})
    model.learn(200)
    training = dataclasses.replace(model.settings.model_training, gradient_steps=2)
    result = model.trainer.training_round(training, model.settings.validator_training, 0, 0.5, True, np.random.default_rng(0))
    assert result is not None and not result.diverged
    logged |= {f"dyna/{key}" for key in result.metrics}
    assert len(logged) > 25 and "dyna/validator_heldout_real_acc" in logged  # the scan and the round found the keys
    page = (ROOT / "docs" / "metrics.md").read_text()
    assert sorted(key for key in logged if f"`{key}`" not in page) == []


def test_the_generated_pages_are_current():
    for name, make in PAGES.items():
        assert (ROOT / "docs" / name).read_text() == make(), f"docs/{name} is stale: python docs/generate.py"


def test_local_links_of_the_readme_the_docs_and_the_results_exist():
    results = ROOT / "benchmarks" / "results"
    for page in [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *results.glob("*.md"), *results.glob("studies/*.md")]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if target.startswith(("http://", "https://")):
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(ROOT)} links to missing {target}"


def test_the_readme_is_a_front_door():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    commands = re.search(r"```bash\n(.*?)```", readme, re.S)
    assert commands is not None and "make test" in commands.group(1) and "make demo" in commands.group(1)


def test_each_study_has_its_page_in_the_results_index_and_its_regenerating_command():
    results = ROOT / "benchmarks" / "results"
    index = (results / "README.md").read_text()
    studies = sorted((results / "studies").glob("*.md"))
    assert len(studies) >= 14
    for page in studies:
        assert f"(studies/{page.name})" in index, f"{page.name} is not in the results index"
        assert re.search(r"python benchmarks/\w+\.py|make (bench|demo)", page.read_text()), f"{page.name} names no command"
    # a link to a section of another page names an anchor that page has (a heading, or an <a id>)
    for page in [*(ROOT / "docs").glob("*.md"), *studies]:
        for target, anchor in re.findall(r"\]\(([^)#\s]*studies/[\w]+\.md|[\w]+\.md)#([^)\s]+)\)", page.read_text()):
            linked = (page.parent / target).resolve()
            if linked.parent != (results / "studies").resolve():
                continue
            text = linked.read_text()
            headings = {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in re.findall(r"(?m)^#+ (.*)$", text)}
            assert anchor in headings or f'<a id="{anchor}">' in text, f"{page.name} links to a missing {target}#{anchor}"


def test_every_test_the_guarantees_page_names_exists():
    """Each promise on docs/guarantees.md names the test that checks it: a renamed or removed test leaves a promise
    unchecked, so the page must follow."""
    text = (ROOT / "docs" / "guarantees.md").read_text()
    named = re.findall(r"`(tests/[\w/]+\.py)::(\w+)`", text)
    assert len(named) > 30  # the pattern found the page's references
    missing = [f"{path}::{name}" for path, name in named if not re.search(rf"def {name}\(", (ROOT / path).read_text())]
    assert missing == []
