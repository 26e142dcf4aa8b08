"""The classical kinematic tracking law of Kanayama et al. (1990), the suite's baseline.

Y. Kanayama, Y. Kimura, F. Miyazaki, T. Noguchi, "A stable tracking control method for an
autonomous mobile robot", ICRA 1990. With the reference (x_r, y_r, θ_r, v_r, ω_r) and the
error in the rover frame::

    e_x =  cos θ·(x_r − x) + sin θ·(y_r − y)
    e_y = −sin θ·(x_r − x) + cos θ·(y_r − y)
    e_θ = θ_r − θ   (wrapped)

    v = v_r·cos e_θ + k_x·e_x
    ω = ω_r + v_r·(k_y·e_y + k_θ·sin e_θ)

θ_r = atan2(ẏ_r, ẋ_r), v_r = |ṗ_r|, ω_r = (ẋ_r·ÿ_r − ẏ_r·ẍ_r)/v_r². The gains are the
critically damped set k_θ = 2·√k_y used for a small rover at ~1 m/s: k_x = 2 /s, k_y = 4 /m²,
k_θ = 4 /m (Kanayama's own 10 /s, 64 /m², 16 /m go unstable at 10 Hz on every case here).
It is implemented here, in the benchmarks, only as the yardstick the project's controller
must beat; it is not a mode of the driver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rover_driver.control.angles import wrap_to_pi
from rover_driver.types import Pose2D, Reference


@dataclass(frozen=True, slots=True)
class KanayamaGains:
    k_x: float = 2.0  # 1/s
    k_y: float = 4.0  # 1/m²
    k_theta: float = 4.0  # 1/m


def kanayama(pose: Pose2D, ref: Reference, gains: KanayamaGains) -> tuple[float, float]:
    """(v, ω) of the law for the pose and the reference at the same time."""
    v_r = math.hypot(ref.vx, ref.vy)
    theta_r = math.atan2(ref.vy, ref.vx) if v_r > 1e-9 else pose.theta
    omega_r = (ref.vx * ref.ay - ref.vy * ref.ax) / (v_r * v_r) if v_r > 1e-9 else 0.0
    dx, dy = ref.x - pose.x, ref.y - pose.y
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    e_x = c * dx + s * dy
    e_y = -s * dx + c * dy
    e_theta = wrap_to_pi(theta_r - pose.theta)
    v = v_r * math.cos(e_theta) + gains.k_x * e_x
    omega = omega_r + v_r * (gains.k_y * e_y + gains.k_theta * math.sin(e_theta))
    return v, omega
