import math

import numpy as np
import pytest

from sb3_dyna import SAGreedySchedule
from sb3_dyna.schedules import curriculum_stage, estimate_total_episodes


def eq2(n, N, eps0=1.0, epsf=0.01, beta=0.5):
    return epsf + (eps0 - epsf) / (1 + np.exp(beta * (n - N / 5)))


@pytest.mark.parametrize("beta", [0.05, 0.5, 2.0])
@pytest.mark.parametrize("total", [50, 500, 10_000])
def test_sa_schedule_equals_eq2(beta, total):
    schedule = SAGreedySchedule(1.0, 0.01, beta)
    for n in np.linspace(0, total, 37):
        assert schedule(n, total) == pytest.approx(eq2(n, total, beta=beta), rel=1e-12, abs=1e-15)


def test_sa_schedule_shape():
    schedule = SAGreedySchedule(1.0, 0.01, 0.5)
    assert schedule(100, 500) == pytest.approx(0.505)  # midpoint at N/5
    assert schedule(0, 500) > 0.999 and schedule(499, 500) < 0.0101
    assert schedule(10**7, 500) == pytest.approx(0.01)  # no overflow far past N/5
    assert schedule(3, math.inf) == pytest.approx(1.0)  # N unknown yet: still exploring fully


def test_sa_schedule_rejects_bad_values():
    with pytest.raises(ValueError, match="beta"):
        SAGreedySchedule(beta=0.0)
    with pytest.raises(ValueError, match="final_eps"):
        SAGreedySchedule(final_eps=1.5)


def test_total_episode_estimate():
    assert estimate_total_episodes(0, 100, 1000) == math.inf
    # 10 episodes in 200 steps: 20 steps each, 800 steps left -> 40 more
    assert estimate_total_episodes(10, 200, 1000) == pytest.approx(50)
    assert estimate_total_episodes(10, 1200, 1000) == pytest.approx(10)


def test_curriculum_stage():
    assert [curriculum_stage(n, (10, 20)) for n in (0, 9, 10, 19, 20, 1000)] == [0, 0, 1, 1, 2, 2]


def test_adaptive_horizon_follows_how_deep_rollouts_are_accepted():
    from sb3_dyna.schedules import next_planning_horizon

    assert next_planning_horizon(np.full(100, 4), 4, 10) == 8  # all accepted through K: look twice as deep
    assert next_planning_horizon(np.full(100, 8), 8, 10) == 10  # ... up to the bound
    lengths = np.r_[np.zeros(50), np.full(40, 2), np.full(10, 7)]  # 90% accepted 2 steps or fewer
    assert next_planning_horizon(lengths, 10, 10) == 3
    assert next_planning_horizon(np.zeros(100), 5, 10) == 1  # nothing accepted: the shortest rollouts
    assert next_planning_horizon(np.array([]), 5, 10) == 5


def test_adaptive_horizon_in_training(tmp_path):
    from stable_baselines3.common.logger import configure

    from sb3_dyna import DynaDQN
    from tests.conftest import FAST_DYNA
    from tests.test_run import logged_columns

    def horizons(name, **kwargs):
        model = DynaDQN("MlpPolicy", "CartPole-v1", seed=0, adaptive_horizon=True, **{**FAST_DYNA, "planning_horizon": 8, **kwargs})
        logger = configure(str(tmp_path / name), ["csv"])
        model.set_logger(logger)
        model.learn(600, log_interval=1)
        _, rows = logged_columns(logger)
        return [int(float(row["dyna/planning_horizon"])) for row in rows if row.get("dyna/planning_horizon")]

    strict = horizons(
        "strict", validator_acceptance="threshold", validator_threshold=0.99
    )  # most frames rejected early: K shrinks below the bound
    assert strict[0] == 8 and min(strict) < 8
    assert set(horizons("rollout_dyna", use_validator=False)) == {8}  # no acceptance rule: every rollout runs to the bound
