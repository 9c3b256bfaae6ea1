"""``nervenet-jax render``: an off-screen clip of a policy, read back."""

import numpy as np
import pytest

from nervenet_jax.cli import main


@pytest.fixture(scope="module")
def can_render():
    import mujoco

    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    try:
        mujoco.Renderer(m, 8, 8).close()
    except Exception as err:  # no OpenGL platform on this machine
        pytest.skip(f"no off-screen OpenGL here: {err}")


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_a_rendered_clip_reads_back(suffix, can_render, root, tmp_path, capsys):
    import imageio.v2 as imageio

    out = tmp_path / f"clip{suffix}"
    assert main(["render", str(root / "checkpoints" / "nervenet" / "SnakeThree"), "--env",
                 "SnakeFour", "--steps", "12", "--every", "2", "--width", "96", "--height",
                 "64", "--out", str(out)]) == 0
    assert "6 frames of 96x64" in capsys.readouterr().out
    frames = imageio.mimread(out)
    assert len(frames) == 6 and frames[0].shape[:2] == (64, 96)
    video = np.stack([f[..., :3] for f in frames]).astype(float)
    assert video.std() > 5  # not blank
    assert np.abs(np.diff(video, axis=0)).mean() > 0  # the body moves


@pytest.mark.parametrize("argv,message", [
    (["render", "random", "--env", "SnakeThree", "--out", "clip.avi"], ".mp4 or a .gif"),
    (["render", "random", "--env", "Nope", "--out", "clip.gif"], "known environments"),
    (["render", "random", "--out", "clip.gif"], "needs --env"),
])
def test_bad_render_input_exits_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
