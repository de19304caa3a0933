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
