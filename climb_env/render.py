"""Top view of the scene: wall, rock, climber, SHS sector, UAVs, cameras, sight lines.

Pure drawing from plain arrays (`TopViewFrame`) to an RGB image, with
matplotlib's Agg canvas and no pyplot state, so it runs headless.
`TopViewRenderer` keeps one figure and its artists and only updates their data
between frames (much faster than redrawing a figure); `render_top_view` is the
one-shot form. `HumanViewer` shows frames in a window when a display exists.

Angles follow SPEC §1: the sector runs CLOCKWISE from `sector_a0` by `sector_alpha`.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon, Wedge

#: Colours (RGB in [0, 1]); sight lines are pure red / green so tests can find them.
OCCLUDED_COLOUR = (1.0, 0.0, 0.0)
CLEAR_COLOUR = (0.0, 0.6, 0.0)
ROCK_COLOUR = (0.55, 0.48, 0.42)
WALL_COLOUR = (0.25, 0.2, 0.15)
SHS_COLOUR = (0.55, 0.75, 0.95)
FOV_COLOUR = (1.0, 0.85, 0.3)
UAV_COLOUR = (0.1, 0.25, 0.75)
CLIMBER_COLOUR = (0.45, 0.0, 0.55)
#: Points along each camera cone's arc.
FOV_ARC_POINTS = 9
#: Margin around the scene's extent, as a fraction of it.
VIEW_MARGIN = 0.15


def _array(name: str, value: np.ndarray, shape: tuple[int | None, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, a.shape)):
        want = "(" + ", ".join("k" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} has a NaN or inf entry")
    return a


@dataclass(frozen=True)
class TopViewFrame:
    """What one top-view frame shows, as plain arrays (metres, radians)."""

    wall: np.ndarray  #: (m, 2) the wall polyline W
    climber: np.ndarray  #: (2,) c, also the SHS sector's apex
    uav_positions: np.ndarray  #: (n, 2)
    uav_yaws: np.ndarray  #: (n,) camera headings psi
    occluded: np.ndarray  #: (n,) bool: the sight line UAV -> climber is blocked
    camera_half_fov: float = np.radians(30.0)  #: half the camera's horizontal field of view
    sector_radius: float = 0.0  #: l; 0 draws no sector (an empty SHS)
    sector_a0: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0]))  #: (2,) direction of a0 - c
    sector_alpha: float = 0.0  #: alpha_{n+1}, clockwise from sector_a0
    rock: np.ndarray | None = None  #: (k, 2) rock polygon to fill, or None
    set_points: np.ndarray | None = None  #: (n, 2) the formation's a_i, or None
    title: str = ""

    def __post_init__(self) -> None:
        wall = _array("wall", self.wall, (None, 2))
        if wall.shape[0] < 2:
            raise ValueError(f"wall must hold at least 2 points, got {wall.shape[0]}")
        pos = _array("uav_positions", self.uav_positions, (None, 2))
        n = pos.shape[0]
        object.__setattr__(self, "wall", wall)
        object.__setattr__(self, "climber", _array("climber", self.climber, (2,)))
        object.__setattr__(self, "uav_positions", pos)
        object.__setattr__(self, "uav_yaws", _array("uav_yaws", self.uav_yaws, (n,)))
        occ = np.asarray(self.occluded)
        if occ.shape != (n,):
            raise ValueError(f"occluded must have shape ({n},), got {occ.shape}")
        object.__setattr__(self, "occluded", occ.astype(bool))
        a0 = _array("sector_a0", self.sector_a0, (2,))
        if not np.hypot(*a0) > 0:
            raise ValueError("sector_a0 must be a non-zero direction")
        object.__setattr__(self, "sector_a0", a0)
        for name in ("camera_half_fov", "sector_radius", "sector_alpha"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
        if self.rock is not None:
            object.__setattr__(self, "rock", _array("rock", self.rock, (None, 2)))
        if self.set_points is not None:
            object.__setattr__(self, "set_points", _array("set_points", self.set_points, (None, 2)))


class TopViewRenderer:
    """Reusable Agg figure for `TopViewFrame`s: `render(frame) -> (H, W, 3) uint8`."""

    def __init__(self, width: int = 640, height: int = 480, dpi: int = 100) -> None:
        if int(width) < 16 or int(height) < 16:
            raise ValueError(f"width and height must be >= 16 pixels, got {width} x {height}")
        self.width, self.height = int(width), int(height)
        self.fig = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.08, 0.1, 0.9, 0.82))
        ax = self.ax
        ax.set_facecolor("white")
        # Artists are made once; render() only updates their data.
        self._rock = ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=ROCK_COLOUR, ec="none", zorder=1))
        self._sector = ax.add_patch(Wedge((0, 0), 1, 0, 0, fc=SHS_COLOUR, ec=SHS_COLOUR, alpha=0.35, zorder=2))
        self._wall = ax.add_line(Line2D([], [], color=WALL_COLOUR, lw=1.5, zorder=3))
        self._fov = ax.add_collection(PolyCollection([], fc=FOV_COLOUR, ec="none", alpha=0.35, zorder=4))
        self._sight = ax.add_collection(LineCollection([], lw=2.5, zorder=5))
        self._set_points = ax.add_line(
            Line2D([], [], ls="none", marker="x", ms=7, mew=1.5, color=UAV_COLOUR, zorder=6)
        )
        self._uavs = ax.add_line(Line2D([], [], ls="none", marker="o", ms=7, color=UAV_COLOUR, zorder=7))
        self._climber = ax.add_line(Line2D([], [], ls="none", marker="*", ms=14, color=CLIMBER_COLOUR, zorder=8))
        self._title = ax.set_title("", fontsize=10)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.tick_params(labelsize=7)

    def render(self, frame: TopViewFrame) -> np.ndarray:
        """Draw `frame` and return the image, (height, width, 3) uint8."""
        c = frame.climber
        pos = frame.uav_positions
        self._wall.set_data(frame.wall[:, 0], frame.wall[:, 1])
        self._rock.set_visible(frame.rock is not None)
        if frame.rock is not None:
            self._rock.set_xy(frame.rock)
        self._update_sector(frame)
        self._climber.set_data([c[0]], [c[1]])
        self._uavs.set_data(pos[:, 0], pos[:, 1])
        sp = frame.set_points if frame.set_points is not None else np.zeros((0, 2))
        self._set_points.set_data(sp[:, 0], sp[:, 1])
        self._sight.set_segments(np.stack([pos, np.broadcast_to(c, pos.shape)], axis=1))
        self._sight.set_color(np.where(frame.occluded[:, None], OCCLUDED_COLOUR, CLEAR_COLOUR))
        self._fov.set_verts(self._camera_cones(frame))
        self._title.set_text(frame.title)
        self._set_view(frame, sp)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def _update_sector(self, frame: TopViewFrame) -> None:
        show = frame.sector_radius > 0 and frame.sector_alpha > 0
        self._sector.set_visible(show)
        if show:
            start = np.degrees(np.arctan2(frame.sector_a0[1], frame.sector_a0[0]))
            # Wedge sweeps ccw from theta1 to theta2: clockwise from a0 is ccw up to it.
            self._sector.set_center(tuple(frame.climber))
            self._sector.set_radius(frame.sector_radius)
            self._sector.set_theta1(start - np.degrees(frame.sector_alpha))
            self._sector.set_theta2(start)

    @staticmethod
    def _camera_cones(frame: TopViewFrame) -> np.ndarray:
        """(n, FOV_ARC_POINTS + 1, 2) polygons: apex at the UAV, reaching the climber's range."""
        pos = frame.uav_positions
        reach = np.maximum(np.linalg.norm(frame.climber - pos, axis=1), 1.0)
        ang = frame.uav_yaws[:, None] + np.linspace(-frame.camera_half_fov, frame.camera_half_fov, FOV_ARC_POINTS)
        arc = pos[:, None, :] + reach[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        return np.concatenate([pos[:, None, :], arc], axis=1)

    def _set_view(self, frame: TopViewFrame, set_points: np.ndarray) -> None:
        """Centre on the climber; equal scale in x and y for this axes' pixel shape."""
        c = frame.climber
        pts = np.concatenate([frame.uav_positions, set_points]) - c
        span = max(frame.sector_radius, float(np.abs(pts).max(initial=0.0)), 1.0) * (1 + VIEW_MARGIN)
        box = self.ax.get_position()
        aspect = (box.width * self.width) / (box.height * self.height)
        hx, hy = span * max(aspect, 1.0), span * max(1.0 / aspect, 1.0)
        self.ax.set_xlim(c[0] - hx, c[0] + hx)
        self.ax.set_ylim(c[1] - hy, c[1] + hy)


def render_top_view(frame: TopViewFrame, width: int = 640, height: int = 480) -> np.ndarray:
    """One-shot `TopViewRenderer(width, height).render(frame)`; reuse a renderer for video."""
    return TopViewRenderer(width, height).render(frame)


def has_display() -> bool:
    """Whether a window can be opened (macOS/Windows, or an X11/Wayland display)."""
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class HumanViewer:
    """The `human` render mode: shows frames in a matplotlib window, if there is a display."""

    def __init__(self, width: int = 640, height: int = 480) -> None:
        self._renderer = TopViewRenderer(width, height)
        self._image = None

    def show(self, frame: TopViewFrame, pause: float = 1e-3) -> bool:
        """Draw `frame` in the window; False (and nothing shown) without a display."""
        if not has_display():
            return False
        import matplotlib.pyplot as plt  # only here: pyplot picks an interactive backend

        rgb = self._renderer.render(frame)
        if self._image is None or not plt.fignum_exists(self._image.figure.number):
            fig = plt.figure(figsize=(rgb.shape[1] / 100, rgb.shape[0] / 100), dpi=100)
            ax = fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._image = ax.imshow(rgb)
        else:
            self._image.set_data(rgb)
        plt.pause(pause)
        return True

    def close(self) -> None:
        if self._image is not None:
            import matplotlib.pyplot as plt

            plt.close(self._image.figure)
            self._image = None
