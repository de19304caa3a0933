import numpy as np
from PIL import Image

from sb3_dyna import DynaDQN, make_minatar_env
from sb3_dyna.visualize import imagine_beside_real, save_gif, save_strip
from tests.conftest import FAST_DYNA


def test_strip_and_gif_compare_with_the_real_environment(tmp_path):
    model = DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1", seed=0), seed=0, **FAST_DYNA).learn(300)
    result = imagine_beside_real(model, make_minatar_env("MinAtar/Breakout-v1", seed=1), horizon=5, warmup_steps=3)
    assert 1 <= len(result.real) <= 5 and result.real.shape == result.imagined.shape
    assert ((0 <= result.scores) & (result.scores <= 1)).all()
    expected = ((result.real.astype(float) - result.imagined) ** 2).reshape(len(result.real), -1).mean(1)
    np.testing.assert_allclose(result.squared_error, expected)
    png = save_strip(result, tmp_path / "strip.png")
    gif = save_gif(result, tmp_path / "strip.gif")
    assert Image.open(png).size[0] > 100 and Image.open(gif).n_frames == len(result.real)
