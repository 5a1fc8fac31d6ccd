"""The annotated frame shows what it claims: ROIs, boxes, mask, array inset, legend, text."""

from __future__ import annotations

import numpy as np

from neuroflow_hil.live.overlay import (
    BOX_COLOUR,
    MASK_ALPHA,
    MASK_COLOUR,
    ROI_COLOUR,
    OverlayInputs,
    colour_wheel,
    draw_overlay,
)


def red_for_rightward(flow: np.ndarray) -> np.ndarray:
    """A minimal colour code for these tests: red where u > 0, blue where u < 0."""
    out = np.zeros((*flow.shape[:2], 3), np.uint8)
    out[flow[..., 0] > 0] = (0, 0, 255)
    out[flow[..., 0] < 0] = (255, 0, 0)
    return out


def test_rois_boxes_and_mask_are_drawn_in_their_colours() -> None:
    frame = np.full((240, 320), 100, np.uint8)
    mask = np.zeros((240, 320), bool)
    mask[150:170, 40:60] = True
    out = draw_overlay(OverlayInputs(frame, rois=[(100, 50, 60, 40)], boxes=[(200, 120, 30, 30)],
                                     mask=mask))
    assert out.shape == (240, 320, 3) and out.dtype == np.uint8
    assert tuple(out[50, 120]) == ROI_COLOUR  # top edge of the ROI
    assert tuple(out[70, 130]) == (100, 100, 100)  # inside the ROI, no flow given: untouched
    assert tuple(out[121, 215]) == BOX_COLOUR  # 1 px inside its rectangle (the ROI line)
    inside = out[160, 50].astype(int)
    expected = MASK_ALPHA * np.array(MASK_COLOUR) + (1 - MASK_ALPHA) * 100
    assert abs(inside - expected).max() <= 2
    assert frame[50, 120] == 100  # the input is not drawn on


def test_flow_is_coloured_inside_rois_only() -> None:
    frame = np.full((200, 200), 0, np.uint8)
    flow = np.zeros((200, 200, 2), np.float32)
    flow[..., 0] = 3.0  # rightward everywhere; only the ROI may show it
    out = draw_overlay(OverlayInputs(frame, rois=[(20, 120, 50, 50)], flow=flow),
                       red_for_rightward)
    assert out[140, 40, 2] > 100 and out[140, 40, 0] == 0
    assert tuple(out[100, 100]) == (0, 0, 0)


def test_array_inset_shows_each_cell_and_text_is_drawn() -> None:
    frame = np.full((400, 400), 128, np.uint8)
    state = np.zeros((4, 4), np.uint8)
    state[0, 3] = 255
    out = draw_overlay(OverlayInputs(frame, array_state=state, lines=["fps 60.0"]))
    size = round(400 * 0.2)
    cell = size // 4
    x0 = 400 - 4 * cell - 6
    hot = out[6 + cell // 2, x0 + 3 * cell + cell // 2]
    cold = out[6 + cell // 2, x0 + cell // 2]
    assert hot.astype(int).sum() > 400 and cold.astype(int).sum() < 60
    assert (out[:20, :60] == 255).any()  # white text on its black band
    assert (out[:20, :60] == 0).any()


def test_colour_wheel_legend_is_a_disc_scaled_to_the_coloriser() -> None:
    wheel = colour_wheel(41, red_for_rightward)
    assert tuple(wheel[20, 38]) == (0, 0, 255) and tuple(wheel[20, 2]) == (255, 0, 0)
    assert tuple(wheel[0, 0]) == (0, 0, 0)


def test_legend_rim_is_the_colorisers_saturation_speed() -> None:
    from neuroflow_hil.live.runner import FlowColours
    from neuroflow_hil.vision.colorwheel import flow_to_color

    code = FlowColours(20.0)
    wheel = colour_wheel(41, code)
    rim = flow_to_color(np.array([[[20.0 * 20.0 / 20.5, 0.0]]], np.float32), max_flow=20.0)
    assert np.abs(wheel[20, 40].astype(int) - rim[0, 0].astype(int)).max() <= 3
    assert wheel[20, 40].astype(int).min() < 100  # saturated, not the pale centre
