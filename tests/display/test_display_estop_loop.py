"""The E-stop key zeroes the torque command within one control tick."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import pygame  # noqa: E402

from bbw_sim.config import load_config
from bbw_sim.display.channels import EStopFlag  # noqa: E402
from bbw_sim.display.keys import KeyHandler  # noqa: E402
from bbw_sim.rig.bus import load_protocol  # noqa: E402
from bbw_sim.rig.protocol import NODE_RIG  # noqa: E402
from bbw_sim.timebase.live import SimulatorLink  # noqa: E402
from bbw_sim.trial import TrialSpec  # noqa: E402

STROKE_M = 0.04


def test_estop_key_zeroes_the_torque_command_on_the_next_tick():
    cfg = load_config(rig="ci")
    sim_proto = load_protocol(cfg)
    rig_proto = load_protocol(cfg, node=NODE_RIG)
    mc_rx = rig_proto.receiver()
    link = SimulatorLink(cfg, TrialSpec(2, "gentle-dry", 0), sim_proto)
    flag = EStopFlag()
    keys = KeyHandler(flag)
    dt = cfg.dt
    commands = []
    pressed_at = 50
    for k in range(100):
        now = k * dt
        state = rig_proto.encode_pedal_state(STROKE_M, 40.0, motor_enabled=True)
        state.timestamp = now  # the bus's receive time (the link's rate rule reads it)
        link.receive(state, now)
        if k == pressed_at:  # the subject hits Esc between two ticks
            pygame.init()
            keys.handle(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_ESCAPE, mod=0, unicode="\x1b"), None)
        msg, row = link.step(k * dt, now, estop=flag.is_set())
        commands.append(mc_rx.decode(msg))
    before, after = commands[:pressed_at], commands[pressed_at:]
    assert all(c.enable and c.torque_nm > 1.0 for c in before[10:])  # the pedal was rendering a force
    assert all((not c.enable) and c.torque_nm == 0.0 for c in after)  # from the very next tick on
    assert link.fault == "estop"
    assert any(name == "fault" and f["reason"] == "estop" for name, f in link.events)
