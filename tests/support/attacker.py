"""A hostile (or careless) third process on the CI bus, for tests/rig/test_rig_attacks.py.

    python tests/support/attacker.py MODE RIG_YAML SECONDS TORQUE_NM RECORD_JSON

MODE is one of
  foreign   MotorCommands at 1 kHz with its own counter, the session sniffed off the bus;
  hijack    right after each genuine MotorCommand, one with counter + 1 (the same session);
  flood     random 8-byte payloads on the MotorCommand ID at 5 kHz;
  pedal     right after each genuine PedalState, one with counter + 1 and the stroke at 100 mm.
It waits for the genuine traffic first, then attacks for SECONDS and prints, as JSON, how
many frames it sent, the bus time (epoch s) of its first one, and how many of its own frames the
bus looped back to it.  Every frame it sent, (ID, payload) in the order sent, it writes to
RECORD_JSON: the tests tell its frames from the genuine ones by that record, never by what the
simulator logged.  udp_multicast echoes a sender's own frames even with
receive_own_messages false: the attacker remembers what it sent and never reacts to those
(otherwise "hijack" and "pedal" answer their own frames and become a self-amplifying storm).
"""

from __future__ import annotations

import json
import random
import sys
import time
from collections import Counter

import yaml

from bbw_sim.config import RigConfig
from bbw_sim.rig.bus import open_bus
from bbw_sim.rig.protocol import NODE_RIG, NODE_SIMULATOR, RigProtocol

FLOOD_PER_MS = 5
SPOOF_STROKE_M = 0.100


def main() -> int:
    mode, rig_path, seconds, torque, record_path = (
        sys.argv[1],
        sys.argv[2],
        float(sys.argv[3]),
        float(sys.argv[4]),
        sys.argv[5],
    )
    rig = RigConfig.model_validate(yaml.safe_load(open(rig_path)))
    dbc = rig.dbc
    sim = RigProtocol.from_dbc(dbc, node=NODE_SIMULATOR)
    rigp = RigProtocol.from_dbc(dbc, node=NODE_RIG)
    mc, ps = sim.frame_id("MotorCommand"), sim.frame_id("PedalState")
    bus = open_bus(rig)
    rnd = random.Random(8)
    sent, first = 0, None
    # sniff: a genuine enable=1 MotorCommand (a trial running), its session
    rx = RigProtocol.from_dbc(dbc, node=NODE_RIG).receiver()
    t_end = time.monotonic() + 60
    session = None
    while time.monotonic() < t_end and session is None:
        m = bus.recv(0.1)
        if m is not None and m.arbitration_id == mc:
            f = rx.decode(m)
            if f is not None and f.enable:
                session = f.session
    if session is None:
        print(json.dumps({"error": "no genuine traffic"}))
        return 1
    sim.session = session
    t0 = time.monotonic()
    mine: Counter[tuple[int, bytes]] = Counter()  # (ID, payload) of frames sent, not yet seen back
    record: list[tuple[int, str]] = []  # (ID, payload hex) of every frame sent, in order
    echoes = 0

    def send(msg) -> None:
        nonlocal sent, first
        mine[(msg.arbitration_id, bytes(msg.data))] += 1  # before send: the echo may come back at once
        record.append((msg.arbitration_id, bytes(msg.data).hex()))
        bus.send(msg)
        sent += 1
        if first is None:
            first = time.time()

    n = 0
    while time.monotonic() - t0 < seconds:
        if mode == "foreign":
            send(sim.encode_motor_command(torque, True))
            n += 1
            delay = t0 + n * 1e-3 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        elif mode == "flood":
            for _ in range(FLOOD_PER_MS):
                send(type(sim.disable_frame())(arbitration_id=mc, is_extended_id=False, data=rnd.randbytes(8)))
            n += 1
            delay = t0 + n * 1e-3 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        else:
            m = bus.recv(0.01)
            if m is None:
                continue
            key = (m.arbitration_id, bytes(m.data))
            if mine[key] > 0:  # our own frame, looped back by the bus: not genuine traffic
                mine[key] -= 1
                echoes += 1
                continue
            if mode == "hijack" and m.arbitration_id == mc:
                sim._tx_counter[mc] = ((m.data[6] & 0x0F) + 1) % 16
                send(sim.encode_motor_command(torque, True))
            elif mode == "pedal" and m.arbitration_id == ps:
                rigp._tx_counter[ps] = ((m.data[6] & 0x0F) + 1) % 16
                send(rigp.encode_pedal_state(SPOOF_STROKE_M, 300.0, motor_enabled=True))
    bus.shutdown()
    with open(record_path, "w") as f:
        json.dump(record, f)
    print(json.dumps({"sent": sent, "first_t": first, "session": session, "echoes": echoes}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
