"""A ground station's first seconds with a vehicle, written with pymavlink's own ground
station helpers (``mavutil``: ``wait_heartbeat``, ``param_fetch_all``, ``param_set_send``) the
way MAVProxy uses them: MAVLink 2 via ``MAVLINK20=1``, nothing of rover_driver imported.

``python gcs_probe.py tcp:127.0.0.1:PORT`` prints one JSON object of what it saw.
"""

import itertools
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

TIMEOUT_S = 10.0


def main(connect: str) -> None:
    gcs = mavutil.mavlink_connection(connect, source_system=255, source_component=190)
    seen: dict = {}
    heartbeat = gcs.wait_heartbeat(timeout=TIMEOUT_S)
    seen["heartbeat"] = {"type": heartbeat.type, "autopilot": heartbeat.autopilot}
    # position without asking for any stream (the default MAV1_POSITION rate)
    position = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=TIMEOUT_S)
    seen["global_position_int"] = None if position is None else [position.lat, position.lon]
    status = gcs.recv_match(type="SYS_STATUS", blocking=True, timeout=TIMEOUT_S)
    seen["sys_status"] = status is not None
    # every parameter
    gcs.param_fetch_all()
    deadline = time.monotonic() + TIMEOUT_S
    count = None
    while time.monotonic() < deadline and (count is None or len(gcs.params) < count):
        msg = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if msg is not None:
            count = msg.param_count
    seen["param_count"] = count
    seen["params"] = {name: gcs.params[name] for name in ("SCHED_LOOP_RATE", "WP_SPEED")}
    # set one, read the echo
    gcs.param_set_send("ATC_ACCEL_MAX", 0.5)
    echo = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=TIMEOUT_S)
    seen["param_set_echo"] = None if echo is None else [echo.param_id, echo.param_value]
    # AUTOPILOT_VERSION and HOME_POSITION on request
    for message_id, name in ((148, "AUTOPILOT_VERSION"), (242, "HOME_POSITION")):
        gcs.mav.command_long_send(1, 1, 512, 0, message_id, 0, 0, 0, 0, 0, 0)
        answer = gcs.recv_match(type=name, blocking=True, timeout=TIMEOUT_S)
        seen[name.lower()] = answer is not None
    version = gcs.messages.get("AUTOPILOT_VERSION")
    seen["flight_sw_version"] = None if version is None else version.flight_sw_version
    # the legacy SET_MODE message (older ground stations), acknowledged as ArduPilot does
    gcs.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)  # HOLD
    ack = gcs.recv_match(
        type="COMMAND_ACK", condition="COMMAND_ACK.command==11", blocking=True, timeout=TIMEOUT_S
    )
    seen["set_mode_ack"] = None if ack is None else [ack.command, ack.result]
    deadline = time.monotonic() + TIMEOUT_S
    mode = None
    while time.monotonic() < deadline and mode != "HOLD":
        heartbeat = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        if heartbeat is not None:
            mode = mavutil.mode_mapping_rover.get(heartbeat.custom_mode)
    seen["mode_after_set_mode"] = mode
    # REQUEST_DATA_STREAM: every stream at 4 Hz; the ATTITUDE interval on the vehicle clock
    gcs.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 4, 1)
    times_ms = []
    deadline = time.monotonic() + TIMEOUT_S
    while len(times_ms) < 10 and time.monotonic() < deadline:
        attitude = gcs.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
        if attitude is not None:
            times_ms.append(attitude.time_boot_ms)
    gaps = sorted(b - a for a, b in itertools.pairwise(times_ms[3:]))  # the first: queued
    seen["attitude_interval_ms_after_request_data_stream"] = gaps[len(gaps) // 2] if gaps else None
    gcs.close()
    print(json.dumps(seen))


if __name__ == "__main__":
    main(sys.argv[1])
