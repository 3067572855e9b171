"""The firmware over a plant that has exactly ``sim._wire.PlantLike``'s methods (no probing:
motors-off and e-stop reach the plant's own methods, the truth log reads its ``truth()``)."""

from __future__ import annotations

import pytest

from powerbot.arcos import commands as C
from powerbot.sim.truthlog import truth_snapshot

from ._harness import Harness
from ._kinplant import KinematicPlant


@pytest.mark.parametrize("stop", ["enable-0", "estop"])
def test_firmware_stops_a_kinematic_plant_through_its_plantlike_methods(stop):
    plant = KinematicPlant()
    h = Harness(plant=plant)
    h.open()
    h.send(C.vel(0.3))
    h.run(2.0)
    assert plant.v == pytest.approx(0.3, abs=0.01)
    snap = truth_snapshot(h.fw)
    assert snap["x_m"] == plant.x and snap["v_m_s"] == plant.v and snap["motors_enabled"]
    h.send(C.enable(False) if stop == "enable-0" else C.estop())
    h.run(2.0)
    assert plant.v_set == 0.0 and plant.v == 0.0
