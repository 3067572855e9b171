"""The robot-variant matrix in lockstep (issue 15): every variant of ``sim.variants.MATRIX`` x
both controllers x seed 000's references (the compact circle, the line), each one daemon run
over the wire (``benchmarks.robot_variants.run_cell``: config, controller and velocity-source
factories, latency compensation, gain check, the lockstep simulator with ``--robot-variant``),
with the daemon's default velocity source. Bounded tracking is asserted per cell.

Bounds (RMS / max after ``run.settle_s`` = 10 s; the measured figures are in
docs/robustness.md, ``python -m benchmarks.robot_variants``): the linearizing controller
within the issue's 5 mm RMS on every variant (the encoder-noise + SIP-jitter cell, the
worst, measured 3.9 / 3.6 mm RMS; it was 5.8 / 7.0 mm before ``enn-sg`` heard the Kalman
filter at 10 Hz with a normalised step, and had a 10 mm exception); Kanayama within
20 mm RMS (measured 5-14 mm) -- before latency compensation it diverged by metres on three
of them. Runs are 25 s (the line reference ends at 20 s) to keep the matrix under a minute.
"""

from __future__ import annotations

import pytest

from benchmarks.robot_variants import REFERENCES, run_cell
from powerbot.sim.variants import MATRIX

DURATION_S = 25.0
#: (controller) -> (RMS bound, max bound), m
BOUNDS = {"linearizing": (0.005, 0.015), "kanayama": (0.020, 0.050)}
#: cells with their own bound (measured value in the comment); none since issue 15's fix
EXCEPTIONS: dict[tuple[str, str], tuple[float, float]] = {}

CELLS = [(v, c, r) for v in MATRIX for c in BOUNDS for r in REFERENCES]


@pytest.mark.parametrize("variant,controller,ref", CELLS,
                         ids=[f"{v}-{c}-{r}" for v, c, r in CELLS])
def test_variant_matrix_tracks_bounded(variant, controller, ref):
    cell = run_cell(controller, REFERENCES[ref], MATRIX[variant], duration_s=DURATION_S,
                    variant_name=variant)
    rms_bound, max_bound = EXCEPTIONS.get((variant, controller), BOUNDS[controller])
    print(f"matrix {variant:26s} {controller:12s} {ref:15s} rms {cell.rmse_m * 1e3:6.2f} mm "
          f"max {cell.max_m * 1e3:6.1f} mm delay "
          f"{cell.summary['latency']['identified_delay_s']:.3f} s")
    assert cell.exit in ("completed", "duration"), cell.summary
    assert cell.ticks >= 190
    assert cell.rmse_m < rms_bound, cell.summary
    assert cell.max_m < max_bound, cell.summary
