"""The ``retune.*`` parameters of ``gain_optimizer``: one row each (attribute, name, default,
description, range), declared writable with their range so ``ros2 param set`` takes effect
at once; ``retune.objective`` is checked against :data:`..tuning.retune.OBJECTIVES`."""

from __future__ import annotations

from typing import Any

from ..errors import TuningError
from ..tuning.retune import OBJECTIVES
from .common import declare, setter

__all__ = ["RETUNE_PARAMETERS", "check_objective", "declare_retune_parameters"]


def check_objective(value: str) -> None:
    """Refuse an objective that is not one of :data:`OBJECTIVES`."""
    if value not in OBJECTIVES:
        message = f"retune objective {value!r} must be one of {', '.join(OBJECTIVES)}"
        raise TuningError(message)


RETUNE_PARAMETERS: tuple[tuple[str, str, Any, str, float | None, float | None], ...] = (
    ("sweep_timeout", "sweep_timeout_s", 120.0, "wall time allowed per sweep", 1.0, 36000.0),
    (
        "service_timeout",
        "service_timeout_s",
        10.0,
        "wall time allowed per service call",
        0.1,
        3600.0,
    ),
    (
        "max_mode1_shift",
        "max_mode1_shift",
        0.005,
        "largest relative move of mode 1 that a retune may cause (else it is undone)",
        0.0,
        0.5,
    ),
    (
        "min_static_ratio",
        "min_static_ratio",
        0.25,
        "smallest static gain after a retune, over the one before (else it is undone)",
        0.0,
        1.0,
    ),
    (
        "objective",
        "objective",
        "stroke",
        "gains by: " + " or ".join(OBJECTIVES) + " (stroke: the most static gain that "
        "suppresses the modes and keeps the others retune.margin_db below their level)",
        None,
        None,
    ),
    (
        "margin_db",
        "margin_db",
        1.0,
        "how far below the suppressed modes' peak with uniform drive every other mode "
        "but mode 1 must end, in dB (else the retune is undone)",
        -20.0,
        40.0,
    ),
    (
        "stroke_span_v",
        "stroke_span_v",
        160.0,
        "amplifier output span (limit_high_v - limit_low_v) the usable stroke is given for",
        1e-3,
        1e5,
    ),
    (
        "robust_width",
        "robust_width",
        0.01,
        "robust objective: how far either side of a suppressed mode its response is kept "
        "down, relative to the mode's frequency (the drift it survives)",
        1e-4,
        0.05,
    ),
    (
        "robust_depth_db",
        "robust_depth_db",
        30.0,
        "robust objective: how far that response is kept below the mode's peak with "
        "uniform drive, in dB (then 1 dB less at a time down to 20 dB where no gains can)",
        20.0,
        60.0,
    ),
    (
        "robust_negative_gain",
        "robust_negative_gain",
        30.0 / 130.0,
        "robust objective: lowest gain of a channel, as a fraction of the largest, unless "
        "the request asks for positive gains (30/130: a -30..130 V amplifier keeps its span)",
        0.0,
        1.0,
    ),
    (
        "trial_s",
        "trial_s",
        10.0,
        "trial of a retune's unverified gains, renewed every quarter of it while verifying",
        1.0,
        120.0,
    ),
)
"""(node attribute, parameter name after ``retune.``, default, description, low, high)."""


def declare_retune_parameters(node: Any) -> None:
    """Declare every ``retune.*`` parameter and set its node attribute."""
    for attribute, name, default, text, low, high in RETUNE_PARAMETERS:
        check = check_objective if attribute == "objective" else None
        value = declare(
            node,
            f"retune.{name}",
            default,
            text,
            low=low,
            high=high,
            apply=setter(node, attribute, check),
        )
        setattr(node, attribute, value)
