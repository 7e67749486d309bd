"""Tests of the top-view renderer (climb_env/render.py)."""

from __future__ import annotations

import numpy as np
import pytest

from climb_env.render import (
    CLEAR_COLOUR,
    ROCK_COLOUR,
    TopViewFrame,
    TopViewRenderer,
    render_top_view,
)


def make_frame(occluded, with_rock: bool = True, **kw) -> TopViewFrame:
    """A straight wall along x (air at +y), three UAVs above the climber."""
    x = np.linspace(-30, 30, 61)
    wall = np.column_stack([x, np.zeros_like(x)])
    c = np.zeros(2)
    ang = np.array([0.6, 1.5, 2.5])
    pos = c + 8 * np.column_stack([np.cos(ang), np.sin(ang)])
    args = dict(
        wall=wall,
        climber=c,
        uav_positions=pos,
        uav_yaws=ang + np.pi,
        occluded=np.asarray(occluded, dtype=bool),
        sector_radius=20.0,
        sector_a0=np.array([-1.0, 0.0]),
        sector_alpha=np.pi,
        rock=np.vstack([wall, [[30, -25], [-30, -25]]]) if with_rock else None,
        set_points=pos + 0.3,
        title="frame",
    )
    return TopViewFrame(**(args | kw))


def count_near(img: np.ndarray, rgb, tol: int) -> int:
    target = np.round(np.asarray(rgb) * 255).astype(int)
    return int((np.abs(img.astype(int) - target).max(axis=-1) <= tol).sum())


def red_pixels(img: np.ndarray) -> int:
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return int(((r > 200) & (g < 60) & (b < 60)).sum())


def test_shape_and_dtype():
    img = render_top_view(make_frame([0, 0, 0]))
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    assert render_top_view(make_frame([0, 0, 0]), width=320, height=200).shape == (200, 320, 3)


def test_occluded_sight_lines_are_red_and_clear_ones_green():
    r = TopViewRenderer()
    clear = r.render(make_frame([0, 0, 0]))
    blocked = r.render(make_frame([1, 1, 1]))
    one = r.render(make_frame([0, 1, 0]))
    assert red_pixels(clear) == 0
    assert count_near(clear, CLEAR_COLOUR, 10) > 50
    assert red_pixels(blocked) > 100
    assert count_near(blocked, CLEAR_COLOUR, 10) == 0
    assert 0 < red_pixels(one) < red_pixels(blocked)


def test_rock_fill_colour_appears_only_with_a_rock():
    r = TopViewRenderer()
    assert count_near(r.render(make_frame([0, 0, 0], with_rock=True)), ROCK_COLOUR, 2) > 10_000
    assert count_near(r.render(make_frame([0, 0, 0], with_rock=False)), ROCK_COLOUR, 2) == 0


def test_sector_is_drawn_clockwise_from_a0():
    # a0 along -x, alpha = pi/2 clockwise: the quarter disc at (-x, +y), not (-x, -y).
    r = TopViewRenderer()
    no_uavs = dict(with_rock=False, uav_positions=np.zeros((0, 2)), uav_yaws=np.zeros(0), set_points=None)
    img = r.render(make_frame(np.zeros(0, bool), sector_alpha=np.pi / 2, **no_uavs))
    blank = r.render(make_frame(np.zeros(0, bool), sector_alpha=0.0, **no_uavs))  # same view, no wedge
    changed = np.abs(img.astype(int) - blank.astype(int)).max(axis=-1) > 10
    rows, cols = np.nonzero(changed)
    cx, cy = r.ax.transData.transform((0.0, 0.0))  # the climber's pixel, origin bottom-left
    cy = img.shape[0] - cy
    assert rows.size > 10_000
    assert (cols <= cx + 3).all() and (rows <= cy + 3).all()  # only the (-x, +y) quadrant


def test_deterministic():
    frame = make_frame([1, 0, 1])
    r = TopViewRenderer()
    first = r.render(frame)
    r.render(make_frame([0, 0, 0], with_rock=False))  # state left by another frame must not leak
    np.testing.assert_array_equal(first, r.render(frame))
    np.testing.assert_array_equal(first, render_top_view(frame))


@pytest.mark.parametrize(
    "kw,name",
    [
        (dict(wall=np.zeros((5, 3))), "wall"),
        (dict(uav_yaws=np.zeros(2)), "uav_yaws"),
        (dict(climber=np.array([np.nan, 0.0])), "climber"),
        (dict(sector_a0=np.zeros(2)), "sector_a0"),
        (dict(camera_half_fov=-0.1), "camera_half_fov"),
        (dict(rock=np.zeros((4,))), "rock"),
    ],
)
def test_bad_frame_names_field(kw, name):
    with pytest.raises(ValueError, match=rf"^{name} "):
        make_frame([0, 0, 0], **kw)


def test_bad_occluded_length():
    with pytest.raises(ValueError, match=r"^occluded "):
        make_frame(np.zeros(4, bool))
