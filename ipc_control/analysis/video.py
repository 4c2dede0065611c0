"""
An animation of a recorded run: the robot drawn from the bag, with x, theta and V beside it.

Pure (matplotlib's Agg canvas and Pillow, no pyplot state, no ROS). Each frame shows the cart
(a box centred on the recorded ``x``) and the rod (from the pivot on top of the cart, at the
recorded ``theta`` from upright, positive toward +x), the set-point, and a cursor on the x,
theta and V traces. Frames are taken at fixed steps of plant time (``FPS`` frames per plant
second, so the animation plays in real time), each showing the newest state at or before its
time. ``analyze --video`` writes ``run.gif`` beside the report.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path

from ipc_control.bag.reader import BagData
from ipc_lmi.errors import IpcLmiError
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
import numpy as np
from PIL import Image

FPS = 10                  # frames per second of plant time (and of the animation)
DPI = 64
GIF_COLOURS = 64          # palette size of each frame (the drawing has few colours)
SIZE_IN = (10.0, 4.5)
CART_WIDTH = 0.12         # m, drawn only
CART_HEIGHT = 0.06        # m
ROD_LENGTH = 0.61         # m: the shipped robot's rod (config/physical.yaml, 2 x 0.305 m)
TRACK_MARGIN = 0.4        # m beyond the extremes of x on the drawing
COLORS = {'cart': '#1f77b4', 'rod': '#d62728', 'ref': '#2ca02c', 'cursor': '#444444'}


@dataclass(frozen=True)
class RobotPose:
    """Where the robot is drawn: the cart's lower-left corner and the rod's two ends (m)."""

    cart_corner: tuple[float, float]
    pivot: tuple[float, float]
    tip: tuple[float, float]


def robot_pose(x: float, theta: float, rod_length: float = ROD_LENGTH) -> RobotPose:
    """Return the drawing of the robot at cart position ``x`` and rod angle ``theta`` (rad)."""
    pivot = (x, CART_HEIGHT)
    tip = (x + rod_length * math.sin(theta), CART_HEIGHT + rod_length * math.cos(theta))
    return RobotPose((x - CART_WIDTH / 2.0, 0.0), pivot, tip)


def frame_indices(t_stamp: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Return the states shown: the newest at or before each frame time (plant time)."""
    times = np.arange(t_stamp[0], t_stamp[-1] + 0.5 / fps, 1.0 / fps)
    return np.maximum(np.searchsorted(t_stamp, times + 1e-9, side='right') - 1, 0)


class RunAnimation:
    """The figure of the animation and its moving parts; ``show(k)`` draws state ``k``."""

    def __init__(self, bag: BagData, x_ref: np.ndarray, rod_length: float = ROD_LENGTH) -> None:
        js = bag.joint_states
        self._bag, self._x_ref, self._rod = bag, x_ref, rod_length
        self._t = js.t_stamp - js.t_stamp[0]
        self.figure = Figure(figsize=SIZE_IN, dpi=DPI)
        grid = self.figure.add_gridspec(3, 2, width_ratios=(1.2, 1.0))
        self.scene = self.figure.add_subplot(grid[:, 0])
        low = float(np.nanmin(js.x)) - TRACK_MARGIN
        high = float(np.nanmax(js.x)) + TRACK_MARGIN
        self.scene.set_xlim(low, high)
        self.scene.set_ylim(-0.1, CART_HEIGHT + rod_length * 1.15)
        self.scene.set_aspect('equal')
        self.scene.axhline(0.0, color='black', linewidth=1.0)
        self.scene.set_xlabel('x (m)')
        self.cart = Rectangle((0.0, 0.0), CART_WIDTH, CART_HEIGHT, color=COLORS['cart'])
        self.scene.add_patch(self.cart)
        (self.rod,) = self.scene.plot([], [], color=COLORS['rod'], linewidth=3.0)
        self.ref = self.scene.axvline(0.0, color=COLORS['ref'], linestyle='--', linewidth=1.0)
        self.title = self.scene.set_title('')
        self.cursors = []
        traces = ((js.x, 'x (m)'), (np.degrees(js.theta), 'theta (deg)'))
        for row, (values, label) in enumerate(traces):
            ax = self.figure.add_subplot(grid[row, 1])
            ax.plot(self._t, values, color=COLORS['cart'], linewidth=1.0)
            ax.set_ylabel(label)
            self.cursors.append(ax.axvline(0.0, color=COLORS['cursor'], linewidth=1.0))
        ax = self.figure.add_subplot(grid[2, 1])
        stamps = bag.command_info_stamps  # not None where _paired: command_info is there
        answered = np.clip(stamps if _paired(bag) and stamps is not None else np.array([]),
                           0, None)
        t_v = (answered - js.t_stamp[0]) if answered.size else np.linspace(
            self._t[0], self._t[-1], bag.voltage.values.size)
        ax.step(t_v, bag.voltage.values, where='post', color=COLORS['cart'], linewidth=1.0)
        ax.set_ylabel('V')
        ax.set_xlabel('plant time (s)')
        self.cursors.append(ax.axvline(0.0, color=COLORS['cursor'], linewidth=1.0))
        self.figure.tight_layout()
        # Blitting: the traces are drawn once; each frame restores them and draws only what
        # moves (cart, rod, set-point, cursors, title), ten times faster than a full redraw.
        self._moving = [self.cart, self.rod, self.ref, self.title, *self.cursors]
        for artist in self._moving:
            artist.set_animated(True)
        self.canvas = FigureCanvasAgg(self.figure)
        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)

    def frame(self, k: int) -> np.ndarray:
        """Render state ``k`` and return the image (rows x columns x RGB, uint8)."""
        self.show(k)
        self.canvas.restore_region(self._background)
        for artist in self._moving:
            if artist.axes is None:  # every moving artist was drawn on an axes
                raise IpcLmiError('a moving artist is on no axes')
            artist.axes.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def show(self, k: int) -> RobotPose:
        """Draw state ``k`` of the bag; return the pose drawn."""
        js = self._bag.joint_states
        pose = robot_pose(float(js.x[k]), float(js.theta[k]), self._rod)
        self.cart.set_xy(pose.cart_corner)
        self.rod.set_data([pose.pivot[0], pose.tip[0]], [pose.pivot[1], pose.tip[1]])
        self.ref.set_xdata([self._x_ref[k]] * 2)
        for cursor in self.cursors:
            cursor.set_xdata([self._t[k]] * 2)
        self.title.set_text(f't = {self._t[k]:6.2f} s   x = {js.x[k]:+.3f} m   theta = '
                            f'{math.degrees(js.theta[k]):+.2f} deg')
        return pose


def _paired(bag: BagData) -> bool:
    stamps = bag.command_info_stamps
    return stamps is not None and stamps.size == bag.voltage.values.size


def x_ref_per_state(bag: BagData, x_ref_default: float) -> np.ndarray:
    """Return the set-point in force at each state (receive order), for the drawing."""
    js = bag.joint_states
    series = bag.x_ref
    if series is None or series.t_recv.size == 0:
        return np.full(js.t_stamp.size, x_ref_default)
    idx = np.searchsorted(series.t_recv, js.t_recv, side='right') - 1
    return np.where(idx >= 0, series.values[np.maximum(idx, 0)], series.values[0])


@dataclass(frozen=True)
class VideoInfo:
    """What ``write_video`` wrote: the file's name, its frames and their rate."""

    path: str
    frames: int
    fps: float


def write_video(bag: BagData, path: Path, x_ref_default: float = 0.0,
                rod_length: float = ROD_LENGTH, fps: float = FPS) -> VideoInfo:
    """Render the run as a GIF at ``path``; return how many frames and what they span."""
    animation = RunAnimation(bag, x_ref_per_state(bag, x_ref_default), rod_length)
    frames = frame_indices(bag.joint_states.t_stamp, fps)
    images = [Image.fromarray(animation.frame(int(k))).quantize(colors=GIF_COLOURS)
              for k in frames]
    images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                   duration=round(1000.0 / fps))
    return VideoInfo(path.name, int(frames.size), fps)
