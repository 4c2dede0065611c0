"""
An animation of a recorded run: the robot drawn from the bag, with x, theta and V beside it.

Pure (matplotlib's Agg canvas and Pillow, no pyplot state, no ROS). Each frame shows the cart
(a box centred on the recorded ``x``) and the rod (from the pivot on top of the cart, at the
recorded ``theta`` from upright, positive toward +x), the set-point, and a cursor on the x,
theta and V traces. Frames are taken at fixed steps of plant time (``FPS`` frames per plant
second, so the animation plays in real time), each showing the newest state at or before its
time. ``analyze --video`` writes ``run.gif`` beside the report, with a tqdm progress bar.

Speed (a 100 s bag is 1001 frames): the traces are drawn once and each frame blits only what
moves; the caption (time, x, theta) is drawn by Pillow onto the image, since matplotlib lays
out and rasterises a changed text anew each frame (about two thirds of a frame's time); every
frame is mapped onto one palette, made once from the first frame's exact colours
(``PaletteMapper``: a median-cut quantisation per frame took more time than the drawing).
Frames go one at a time from a generator to Pillow's GIF encoder (Pillow is the encoder;
nothing else is used or downloaded).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Iterator

from ipc_control.bag.reader import BagData
from ipc_lmi.errors import IpcLmiError
from matplotlib import font_manager
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
import numpy as np
from PIL import Image, ImageDraw, ImageFont
from tqdm import tqdm

FPS = 10                  # frames per second of plant time (and of the animation)
DPI = 64
GIF_COLOURS = 64          # palette size of each frame (the drawing has few colours)
SIZE_IN = (10.0, 4.5)
CART_WIDTH = 0.12         # m, drawn only
CART_HEIGHT = 0.06        # m
ROD_LENGTH = 0.61         # m: the shipped robot's rod (config/physical.yaml, 2 x 0.305 m)
TRACK_MARGIN = 0.4        # m beyond the extremes of x on the drawing
COLORS = {'cart': '#1f77b4', 'rod': '#d62728', 'ref': '#2ca02c', 'cursor': '#444444'}
CAPTION_POINTS = 12.0     # caption font size (pt), matplotlib's default title size
CAPTION_FONT = 'DejaVu Sans'   # matplotlib's own font, so the caption matches the axes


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
        # The caption's place: an empty title keeps its room in the layout; Pillow writes the
        # text there (``_caption_at``).
        self.title = self.scene.set_title(' ', fontsize=CAPTION_POINTS)
        self.caption = ''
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
        # moves (cart, rod, set-point, cursors), ten times faster than a full redraw.
        self._moving = [self.cart, self.rod, self.ref, *self.cursors]
        for artist in self._moving:
            artist.set_animated(True)
        self.canvas = FigureCanvasAgg(self.figure)
        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)
        self._font = ImageFont.truetype(
            font_manager.findfont(font_manager.FontProperties(family=CAPTION_FONT)),
            round(CAPTION_POINTS * DPI / 72.0))
        self._caption_at = self._caption_anchor()

    def _caption_anchor(self) -> tuple[float, float]:
        """Return the caption's centre in image pixels (top-left origin): the title's place."""
        box = self.title.get_window_extent(self.canvas.get_renderer())
        height = self.figure.bbox.height
        return ((box.x0 + box.x1) / 2.0, height - (box.y0 + box.y1) / 2.0)

    def frame(self, k: int) -> np.ndarray:
        """Render state ``k`` and return the image (rows x columns x RGB, uint8)."""
        return np.asarray(self.image(k))[:, :, :3].copy()

    def image(self, k: int) -> Image.Image:
        """Render state ``k`` and return it as an RGBA image."""
        self.show(k)
        self.canvas.restore_region(self._background)
        for artist in self._moving:
            if artist.axes is None:  # every moving artist was drawn on an axes
                raise IpcLmiError('a moving artist is on no axes')
            artist.axes.draw_artist(artist)
        buffer = self.canvas.buffer_rgba()
        size = (buffer.shape[1], buffer.shape[0])
        # One copy of the canvas's buffer (a strided RGB view would be copied twice).
        image = Image.frombuffer('RGBA', size, buffer, 'raw', 'RGBA', 0, 1).copy()
        ImageDraw.Draw(image).text(self._caption_at, self.caption, fill=(0, 0, 0),
                                   font=self._font, anchor='mm')
        return image

    def show(self, k: int) -> RobotPose:
        """Draw state ``k`` of the bag; return the pose drawn."""
        js = self._bag.joint_states
        pose = robot_pose(float(js.x[k]), float(js.theta[k]), self._rod)
        self.cart.set_xy(pose.cart_corner)
        self.rod.set_data([pose.pivot[0], pose.tip[0]], [pose.pivot[1], pose.tip[1]])
        self.ref.set_xdata([self._x_ref[k]] * 2)
        for cursor in self.cursors:
            cursor.set_xdata([self._t[k]] * 2)
        self.caption = (f't = {self._t[k]:6.2f} s   x = {js.x[k]:+.3f} m   theta = '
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


class PaletteMapper:
    """
    Map RGB frames onto one palette: the first frame's most frequent exact colours.

    Every part is drawn in each frame, so the first frame has all the drawing's colours; the
    rarest are anti-aliasing shades. A colour of the palette stays exact (Pillow's own
    ``quantize(palette=...)`` looks colours up in a coarse cache and turned white into
    (252, 252, 252)); any other goes to its nearest palette colour, found once and kept in a
    table of all 2^24 colours.
    """

    UNKNOWN = 255   # table entry of a colour not looked up yet (palettes have fewer colours)

    def __init__(self, first: np.ndarray, colours: int = GIF_COLOURS) -> None:
        if not 0 < colours < self.UNKNOWN:
            raise ValueError(f'palette size must be 1 to {self.UNKNOWN - 1}, got {colours}')
        keys, counts = np.unique(self._keys(first), return_counts=True)
        chosen = keys[np.argsort(counts, kind='stable')[::-1][:colours]]
        self.colours = self._rgb(chosen)
        self._table = np.full(1 << 24, self.UNKNOWN, dtype=np.uint8)
        self._table[chosen] = np.arange(chosen.size, dtype=np.uint8)
        self._palette = self.colours.astype(np.uint8).ravel().tolist()

    @staticmethod
    def _keys(rgba: np.ndarray) -> np.ndarray:
        """Return each pixel's colour as one number: its RGBA bytes read as uint32, no A."""
        if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] != 4:
            raise ValueError(f'expected rows x columns x RGBA uint8, got {rgba.shape}')
        return np.ascontiguousarray(rgba).view('<u4')[..., 0] & 0xFFFFFF

    @staticmethod
    def _rgb(keys: np.ndarray) -> np.ndarray:
        return np.stack([keys & 255, (keys >> 8) & 255, (keys >> 16) & 255],
                        axis=1).astype(np.int32)

    def image(self, rgba: np.ndarray) -> Image.Image:
        """Return the palette image of an RGBA frame (rows x columns x 4, uint8)."""
        keys = self._keys(rgba)
        index = self._table[keys]
        unknown = np.unique(keys[index == self.UNKNOWN])
        if unknown.size:
            rgb_new = self._rgb(unknown)
            distance = ((rgb_new[:, None, :] - self.colours[None, :, :]) ** 2).sum(axis=2)
            self._table[unknown] = np.argmin(distance, axis=1).astype(np.uint8)
            index = self._table[keys]
        image = Image.fromarray(index)
        image.putpalette(self._palette)
        return image


def palette_frames(animation: RunAnimation, states: np.ndarray,
                   bar: tqdm | None = None) -> Iterator[Image.Image]:
    """Yield the frames of ``states`` as palette images, all on one palette (PaletteMapper)."""
    mapper: PaletteMapper | None = None
    for k in states:
        rgba = np.asarray(animation.image(int(k)))
        mapper = mapper or PaletteMapper(rgba)
        yield mapper.image(rgba)
        if bar is not None:
            bar.update()


def write_video(bag: BagData, path: Path, x_ref_default: float = 0.0,
                rod_length: float = ROD_LENGTH, fps: float = FPS,
                progress: bool | None = None) -> VideoInfo:
    """
    Render the run as a GIF at ``path``; return how many frames and what they span.

    ``progress``: a tqdm bar on stderr (None: only when stderr is a terminal).
    """
    animation = RunAnimation(bag, x_ref_per_state(bag, x_ref_default), rod_length)
    states = frame_indices(bag.joint_states.t_stamp, fps)
    with tqdm(total=int(states.size), unit='frame', desc='video',
              disable=None if progress is None else not progress) as bar:
        frames = palette_frames(animation, states, bar)
        first = next(frames)
        # optimize=False: the frames share one small palette already; Pillow's per-frame
        # palette squeeze would only cost time.
        first.save(path, save_all=True, append_images=frames, loop=0,
                   duration=round(1000.0 / fps), optimize=False)
    return VideoInfo(path.name, int(states.size), fps)
