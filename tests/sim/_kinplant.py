"""A kinematic stand-in plant for protocol tests that must not depend on the dynamics.

Trapezoidal (rate-limited) v/w setpoint tracking, exact unicycle integration, encoder counts
from wheel travel. Implements ``sim._wire.PlantLike``, exactly what ``PlantPort`` calls on a
plant: motors-off and e-stop are a zero-velocity setpoint, solid walls and absolute limits
are ignored.
"""

from __future__ import annotations

import math

from powerbot.sim._wire import Sensed


class KinematicPlant:
    def __init__(self, half_track_m: float = 0.313, dist_conv_mm: float = 0.5813) -> None:
        self.b = half_track_m
        self.dc = dist_conv_mm / 1000.0
        self.x = self.y = self.th = 0.0
        self.v = self.w = 0.0
        self.v_set = self.w_set = 0.0
        self.lim = dict(max_v_m_s=1.0, max_w_rad_s=1.0, accel_m_s2=0.3, decel_m_s2=0.3,
                        rot_accel_rad_s2=1.0, rot_decel_rad_s2=1.0)
        self.blocked = {"left": False, "right": False}
        self.sl = self.sr = 0.0

    def set_limits(self, **kw: float) -> None:
        self.lim.update(kw)

    def set_velocity(self, v: float, w: float) -> None:
        self.v_set, self.w_set = v, w

    def set_wheel_velocities(self, left: float, right: float) -> None:
        self.v_set, self.w_set = (left + right) / 2, (right - left) / (2 * self.b)

    def set_absolute_limits(self, wheel_m_s: float, w_rad_s: float) -> None:
        pass

    def set_obstacles(self, overlaps, push_out=None) -> None:
        pass

    def set_motors_enabled(self, on: bool) -> None:
        if not on:
            self.set_velocity(0.0, 0.0)

    def emergency_stop(self) -> None:
        self.set_velocity(0.0, 0.0)

    def set_wheel_blocked(self, side: str, blocked: bool) -> None:
        self.blocked[side] = blocked

    @staticmethod
    def _ramp(cur: float, target: float, up: float, down: float, dt: float) -> float:
        a = up if abs(target) > abs(cur) and target * cur >= 0 else down
        step = a * dt
        return target if abs(target - cur) <= step else cur + math.copysign(step, target - cur)

    def advance(self, dt: float) -> None:
        L = self.lim
        self.v = self._ramp(self.v, max(-L["max_v_m_s"], min(L["max_v_m_s"], self.v_set)),
                            L["accel_m_s2"], L["decel_m_s2"], dt)
        self.w = self._ramp(self.w, max(-L["max_w_rad_s"], min(L["max_w_rad_s"], self.w_set)),
                            L["rot_accel_rad_s2"], L["rot_decel_rad_s2"], dt)
        if self.blocked["left"] or self.blocked["right"]:
            self.v = self.w = 0.0
        mid = self.th + self.w * dt / 2
        self.x += self.v * dt * math.cos(mid)
        self.y += self.v * dt * math.sin(mid)
        self.th += self.w * dt
        self.sl += (self.v - self.w * self.b) * dt
        self.sr += (self.v + self.w * self.b) * dt

    def odometry(self):
        return self.x, self.y, self.th

    def true_pose(self):
        return self.x, self.y, self.th

    def sense(self) -> Sensed:
        return Sensed(self.v - self.w * self.b, self.v + self.w * self.b, self.w,
                      int(self.sl / self.dc), int(self.sr / self.dc),
                      self.blocked["left"], self.blocked["right"])

    def truth(self) -> dict:
        return {"x_m": self.x, "y_m": self.y, "th_rad": self.th, "v_m_s": self.v,
                "w_rad_s": self.w}
