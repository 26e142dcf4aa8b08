"""``sim-bridge``: run the simulated rover.

``sim-bridge open-loop`` drives the plant with a constant (v, ω) and prints its path as CSV
(t, x, y, θ), a quick way to check the plant model and a vehicle's geometry by hand. The
bus nodes (``sim-bridge can``, ``sim-bridge mavlink``) arrive with the link issues.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from rover_driver.types import Twist

from sim_bridge import plant


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sim-bridge", description="The simulated rover.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    open_loop = commands.add_parser(
        "open-loop",
        help="drive the plant with a constant (v, ω) and print t,x,y,theta as CSV",
    )
    open_loop.add_argument("--v", type=float, default=0.5, help="forward speed (m/s)")
    open_loop.add_argument("--omega", type=float, default=0.0, help="yaw rate (rad/s)")
    open_loop.add_argument("--duration", type=float, default=10.0, help="seconds")
    open_loop.add_argument("--rate", type=float, default=10.0, help="output rows per second")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    values = (args.v, args.omega, args.duration, args.rate)
    if not all(math.isfinite(v) for v in values) or args.duration <= 0 or args.rate <= 0:
        print(
            "error: --v and --omega must be finite; --duration and --rate must be > 0",
            file=sys.stderr,
        )
        return 1
    rows = round(args.duration * args.rate)
    if rows > 1_000_000:
        print("error: more than 1,000,000 rows requested", file=sys.stderr)
        return 1
    dt = 1.0 / args.rate
    state = plant.PlantState(0.0, 0.0, 0.0, 0.0)
    command = Twist(args.v, args.omega)
    print("t_s,x_m,y_m,theta_rad")
    for k in range(rows + 1):
        pose = plant.measure(plant.PlantState(k * dt, state.x, state.y, state.theta))
        print(f"{pose.t:.6f},{pose.x:.6f},{pose.y:.6f},{pose.theta:.6f}")
        state = plant.step(state, command, dt)
    return 0
