"""The run animation: the robot is drawn where the bag says, and the GIF has one frame per step."""
from __future__ import annotations

import math
from pathlib import Path

from bag_fixtures import SimulatedRun
from ipc_control.analysis import video
from ipc_control.bag.reader import read_bag
from ipc_control.cli import analyze as analyze_cli
import numpy as np
from PIL import Image
import pytest

ROD = 0.61
# The rod is 3 px wide at 64 dpi; a pixel on its middle is its colour within anti-aliasing.
COLOUR_TOL = 60


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])


def test_one_frame_draws_the_robot_at_the_recorded_state(tmp_path: Path) -> None:
    bag = read_bag(SimulatedRun(theta0=0.3, duration_s=2.0).write(tmp_path / 'bag'),
                   progress=False)
    js = bag.joint_states
    k = int(np.argmax(np.abs(js.x)))  # the cart farthest from 0, the rod well tilted
    animation = video.RunAnimation(bag, np.zeros(js.t_stamp.size), ROD)
    pose = animation.show(k)
    x, theta = float(js.x[k]), float(js.theta[k])
    assert pose.pivot == pytest.approx((x, video.CART_HEIGHT), abs=1e-12)
    assert pose.tip == pytest.approx(
        (x + ROD * math.sin(theta), video.CART_HEIGHT + ROD * math.cos(theta)), abs=1e-12)
    assert animation.cart.get_x() == pytest.approx(x - video.CART_WIDTH / 2.0, abs=1e-12)
    assert list(animation.rod.get_xdata()) == pytest.approx([x, pose.tip[0]], abs=1e-12)
    # The pixels: the middle of the rod, where the bag's state puts it, is rod-coloured.
    image = animation.frame(k).astype(int)
    middle = ((pose.pivot[0] + pose.tip[0]) / 2.0, (pose.pivot[1] + pose.tip[1]) / 2.0)
    px, py = animation.scene.transData.transform(middle)
    row, col = int(round(image.shape[0] - py)), int(round(px))
    assert np.abs(image[row, col] - _rgb(video.COLORS['rod'])).max() < COLOUR_TOL
    # ...and a point beside the rod, on the other side of the pivot, is not.
    mirror = animation.scene.transData.transform((2 * x - middle[0], middle[1]))
    far = image[int(round(image.shape[0] - mirror[1])), int(round(mirror[0]))]
    assert np.abs(far - _rgb(video.COLORS['rod'])).max() >= COLOUR_TOL


def test_analyze_video_writes_a_gif_with_a_frame_per_step(tmp_path: Path) -> None:
    bag = SimulatedRun(duration_s=1.0, hold_s=0.2).write(tmp_path / 'bag')
    out = tmp_path / 'out'
    assert analyze_cli.main([str(bag), '--out', str(out), '--video']) == 0
    with Image.open(out / analyze_cli.VIDEO_GIF) as gif:
        frames = gif.n_frames
    # 1.2 s of plant time at 10 frames per plant second, both ends included.
    assert frames == int(round(1.195 * video.FPS)) + 1


def test_the_gif_frames_show_what_the_animation_drew_and_progress_is_shown(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = read_bag(SimulatedRun(theta0=0.3, duration_s=2.0).write(tmp_path / 'bag'),
                   progress=False)
    path = tmp_path / 'run.gif'
    info = video.write_video(bag, path, rod_length=ROD, progress=True)
    assert f'{info.frames}/{info.frames}' in capsys.readouterr().err, 'tqdm bar on stderr'
    animation = video.RunAnimation(bag, np.zeros(bag.joint_states.t_stamp.size), ROD)
    states = video.frame_indices(bag.joint_states.t_stamp)
    with Image.open(path) as gif:
        for index in (0, len(states) // 2, len(states) - 1):
            gif.seek(index)
            shown = np.asarray(gif.convert('RGB')).astype(int)
            drawn = animation.frame(int(states[index])).astype(int)
            # One palette for all frames (the first frame's 64 most frequent colours): the
            # drawing's colours stay exact; a rare anti-aliasing shade goes to its nearest
            # (measured: 98 % of pixels exact, 99.96 % within COLOUR_TOL).
            error = np.abs(shown - drawn).max(axis=2)
            assert np.mean(error == 0) > 0.95
            assert np.mean(error < COLOUR_TOL) > 0.999
    # The caption (time, x, theta) is written on each frame, above the scene.
    animation.show(int(states[-1]))
    assert animation.caption.startswith(f't = {animation._t[states[-1]]:6.2f} s')
