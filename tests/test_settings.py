"""Settings declared once (sb3_dyna.settings): grouped keywords, the deprecated flat ones, old zips, derived docs."""

import dataclasses
import hashlib
import json
import pathlib
import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_dyna import DynaDQN, settings
from sb3_dyna.zoo import check_config

FIXTURES = pathlib.Path(__file__).parent / "fixtures"
DOCS = pathlib.Path(__file__).parent.parent / "docs"
GROUPED = dict(
    learning_starts=100,
    planning_freq=50,
    n_rollouts=8,
    planning_horizon=3,
    validator_acceptance="threshold",
    validator_threshold=1e-6,  # D still trains and scores; nearly every frame passes, so rows are injected
    buffer_size=2000,
    model_training_kwargs={"learning_starts": 100, "train_freq": 50, "gradient_steps": 5, "curriculum_switch": (10, 20)},
    validator_training_kwargs={"gradient_steps": 5},
    recent_buffer_kwargs={"buffer_size": 500},
    imagined_kwargs={"update_schedule": "burst"},
    planner_kwargs={"sticky_action_prob": 0.1},
    model_kwargs={"predict_termination": True},
)
FLAT = dict(
    learning_starts=100,
    planning_freq=50,
    n_rollouts=8,
    planning_horizon=3,
    validator_acceptance="threshold",
    validator_threshold=1e-6,
    buffer_size=2000,
    model_learning_starts=100,
    model_train_freq=50,
    model_gradient_steps=5,
    model_curriculum_switch=(10, 20),
    validator_gradient_steps=5,
    recent_buffer_size=500,
    imagined_update_schedule="burst",
    sticky_action_prob=0.1,
    model_predict_termination=True,
)


def weights_digest(model: DynaDQN) -> str:
    h = hashlib.sha256()
    for name in ("policy", "env_model", "validator"):
        for value in getattr(model, name).state_dict().values():
            h.update(value.cpu().numpy().tobytes())
    for column in model.replay_buffer.stored_imagined():
        h.update(np.ascontiguousarray(column).tobytes())
    return h.hexdigest()


def test_flat_keywords_warn_and_equal_grouped_ones():
    # each built and trained in turn: SB3 seeds torch's global generator when it builds a model
    with pytest.warns(DeprecationWarning, match=r"model_train_freq= is deprecated: pass model_training_kwargs=\{'train_freq': \.\.\.\}"):
        flat = DynaDQN("MlpPolicy", "CartPole-v1", seed=3, device="cpu", **FLAT)
    flat.learn(400)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the grouped form warns about nothing
        grouped = DynaDQN("MlpPolicy", "CartPole-v1", seed=3, device="cpu", **GROUPED)
    grouped.learn(400)
    assert flat.settings == grouped.settings
    assert grouped.n_imagined > 0 and grouped.n_model_updates > 0
    assert weights_digest(flat) == weights_digest(grouped)
    with pytest.warns(DeprecationWarning, match=r"DynaDQN.model_train_freq is deprecated"):
        assert flat.model_train_freq == 50  # old attribute reads still answer


def test_a_flat_keyword_overrides_its_group_and_the_defaults_fill_the_rest():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        model = DynaDQN("MlpPolicy", "CartPole-v1", model_training_kwargs={"train_freq": 250, "gradient_steps": 7}, model_train_freq=100)
    training = model.settings.model_training
    assert (training.train_freq, training.gradient_steps) == (100, 7)
    assert training.learning_rate == settings.ModelTrainingSettings.learning_rate  # the declared default


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"model_learning_rate": float("inf")}, r"model_learning_rate=inf must be a positive float"),
        (
            {"model_training_kwargs": {"learning_rate": float("nan")}},
            r"model_training_kwargs\['learning_rate'\]=nan must be a positive float",
        ),
        ({"model_training_kwargs": {"train_freq": 0}}, r"model_training_kwargs\['train_freq'\]=0 must be an integer >= 1"),
        (
            {"model_training_kwargs": {"trian_freq": 5}},
            r"model_training_kwargs: unknown key\(s\) \['trian_freq'\]; ModelTrainingSettings has",
        ),
        ({"validator_training_kwargs": {"fake_term": "sum"}}, r"validator_training_kwargs\['fake_term'\]='sum' is unknown: use one of"),
        ({"imagined_kwargs": {"buffer_size": 0}}, r"imagined_kwargs\['buffer_size'\]=0 must be None \(imagined rows share"),
        ({"planner_kwargs": {"sticky_action_prob": 1.5}}, r"planner_kwargs\['sticky_action_prob'\]=1.5 must be in \[0, 1\]"),
        ({"model_kwargs": {"outcome_margin": 0.7}}, r"model_kwargs\['outcome_margin'\]=0.7 must be None"),
        ({"model_kwargs": [("arch", "small")]}, r"model_kwargs=\[\('arch', 'small'\)\] must be a dict of ModelSettings keys"),
        ({"sa_beta": float("inf")}, r"sa_beta=inf must be a number > 0"),
    ],
)
def test_bad_grouped_settings_are_named_as_written(kwargs, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with pytest.raises(ValueError, match=match):
            DynaDQN("MlpPolicy", "CartPole-v1", **kwargs)
        with pytest.raises(ValueError, match=match):  # the same check without an environment, as for YAML files
            DynaDQN.check_settings(kwargs)


def test_an_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="unexpected keyword arguments \\['model_trian_freq'\\]"):
        DynaDQN("MlpPolicy", "CartPole-v1", model_trian_freq=5)


def test_every_declared_setting_is_in_the_docstring_and_the_settings_page():
    doc = DynaDQN.__doc__
    page = (DOCS / "settings.md").read_text()
    for name in settings.SWITCH_NAMES:
        assert f":param {name}:" in doc, name
        assert f"| `{name}` |" in page, name
    for group, cls in settings.GROUPS.items():
        assert f":param {group}:" in doc, group
        for field in dataclasses.fields(cls):
            assert f"``{field.name}``" in doc and f"| `{field.name}` |" in page, (group, field.name)
    assert page == settings.settings_markdown(), "docs/settings.md is stale: python docs/generate.py"


def test_a_zip_saved_before_the_settings_were_grouped_loads_predicts_and_continues(tmp_path):
    meta = json.loads((FIXTURES / "legacy_cartpole.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # loading an old zip is not the user's deprecated call
        model = DynaDQN.load(FIXTURES / "legacy_cartpole.zip", device="cpu")
    obs = np.asarray(meta["observations"], dtype=np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], meta["actions"])
    with th.no_grad():
        np.testing.assert_allclose(model.q_net(th.as_tensor(obs)).numpy(), meta["q_values"], rtol=1e-5, atol=1e-6)
    # its flat settings now live in their groups, with their saved values
    saved = meta["seeded_settings"]
    assert model.settings.model_training.train_freq == saved["model_train_freq"]
    assert model.settings.imagined.update_schedule == saved["imagined_update_schedule"]
    assert model.settings.model.outcome_head == "frames"
    assert model.n_model_updates == meta["n_model_updates"] and model.num_timesteps == meta["num_timesteps"]
    assert model.diagnostics.first_action_totals["rollouts"] > 0  # the private tallies moved into diagnostics
    model.set_env(make_vec_env("CartPole-v1", seed=5))
    model.learn(300, reset_num_timesteps=False)
    assert model.num_timesteps == meta["num_timesteps"] + 300
    assert model.n_model_updates > meta["n_model_updates"]
    model.save(tmp_path / "again")  # and saves in the grouped form, which loads again
    again = DynaDQN.load(tmp_path / "again", device="cpu")
    assert again.settings == model.settings and again.model_training_kwargs["train_freq"] == saved["model_train_freq"]


def test_a_group_given_to_load_wins_over_a_zip_of_flat_names_and_stays_the_callers():
    """rl_zoo3's --trained-agent loads with the YAML entry's groups as keywords: as SB3's load lets keywords win over
    saved attributes, a key given there wins over the 0.1 zip's flat value, the zip fills the others, and the
    caller's dict is not written into."""
    meta = json.loads((FIXTURES / "legacy_cartpole.json").read_text())
    given = {"train_freq": meta["seeded_settings"]["model_train_freq"] + 7}
    model = DynaDQN.load(FIXTURES / "legacy_cartpole.zip", device="cpu", model_training_kwargs=given)
    assert model.settings.model_training.train_freq == given["train_freq"]
    assert model.settings.imagined.update_schedule == meta["seeded_settings"]["imagined_update_schedule"]
    assert given == {"train_freq": meta["seeded_settings"]["model_train_freq"] + 7}


def test_merged_layers_settings_key_by_key_inside_a_group_and_shares_no_dict():
    entry = {"planning_horizon": 10, "model_training_kwargs": {"train_freq": 250, "learning_rate": 1e-4}}
    over = {"planning_horizon": 5, "model_training_kwargs": {"train_freq": 500}, "model_batch_size": 8, "model_kwargs": {"arch": "small"}}
    out = settings.merged(entry, over)
    assert out == {
        "planning_horizon": 5,
        "model_training_kwargs": {"train_freq": 500, "learning_rate": 1e-4, "batch_size": 8},  # a flat name joins its group
        "model_kwargs": {"arch": "small"},
    }
    out["model_kwargs"]["arch"] = "nature"
    out["model_training_kwargs"]["train_freq"] = 1
    assert over["model_kwargs"] == {"arch": "small"} and entry["model_training_kwargs"]["train_freq"] == 250


def test_the_shipped_yaml_files_pass_the_generated_check():
    for path in sorted((pathlib.Path(__file__).parent.parent / "zoo_configs").glob("*.yml")):
        check_config(path)  # raises, naming file, entry and key


@pytest.mark.parametrize("cls, declaration", [("EnvironmentModel", "ModelSettings"), ("Planner", "PlannerSettings")])
def test_the_default_classes_defaults_are_the_declared_ones(cls, declaration):
    """A class of the user's own gets its *_kwargs as given, so the default classes' own signature defaults are what
    a subclass inherits: they must be the declared ones (``arch`` is resolved by DynaDQN before it reaches the model)."""
    import inspect

    from sb3_dyna.env_model import EnvironmentModel
    from sb3_dyna.planner import Planner

    signature = inspect.signature({"EnvironmentModel": EnvironmentModel, "Planner": Planner}[cls].__init__).parameters
    for field in dataclasses.fields(getattr(settings, declaration)):
        assert signature[field.name].default == field.default, (cls, field.name)
