"""The simulator's link and the virtual rig in one process, every frame handed over directly
(PedalState, MotorFeedback and RigFault one way; MotorCommand the other), with the bus's
kernel timestamps set to the tick time.  Tests add their own frames (an attacker) in between."""

from __future__ import annotations

from bbw_sim.config import load_config
from bbw_sim.rig.bus import load_protocol
from bbw_sim.rig.plant import VirtualRig
from bbw_sim.rig.protocol import NODE_RIG, new_session
from bbw_sim.timebase.live.link import SimulatorLink
from bbw_sim.trial import TrialSpec

CFG = load_config(rig="ci")
DT = CFG.dt


class Pair:
    def __init__(self, spec: TrialSpec | None = None, cfg=CFG, latency_ticks: int = 0, injections=()) -> None:
        spec = spec or TrialSpec(2, "gentle-dry", 0)
        self.sim_proto = load_protocol(cfg)
        self.sim_proto.session = new_session()
        self.sim = SimulatorLink(cfg, spec, self.sim_proto)
        self.sim.armed = True
        self.rig_proto = load_protocol(cfg, node=NODE_RIG)
        self.rig = VirtualRig(cfg, spec, self.rig_proto, injections)
        self.k = 0
        self.applied: list[float] = []
        self.rows: list[tuple] = []  # the rig's log rows (bbw_sim.rig.plant.PLANT_COLUMNS), one a tick it ran
        self.sent: list = []  # the simulator's MotorCommands
        self.to_rig: list = []  # extra frames for the rig in the next tick (an attacker)
        self.to_sim: list = []  # extra frames for the simulator in the next tick
        self.queued: list = []  # the rig's frames not yet read by the simulator (it stalls)
        self.latency_ticks = latency_ticks  # the rig's frames reach the simulator this many ticks late
        self.in_flight: list = []  # (tick due, frame) on their way to the simulator
        self.to_rig_late: list = []  # the simulator's commands a stalled rig has not read yet

    def tick(self, sim_runs: bool = True, rig_runs: bool = True) -> None:
        now = self.k * DT
        if not rig_runs:  # the rig stalls: nothing read, nothing sent
            self._sim_tick(now, sim_runs)
            self.applied.append(self.rig.torque_nm)
            self.k += 1
            return
        for m in self.to_rig_late:
            self.rig.receive(m, now, now)
        self.to_rig_late.clear()
        for m in self.to_rig:
            m.timestamp = m.timestamp or now
            self.rig.receive(m, now, now)
        self.to_rig.clear()
        state, fb, row = self.rig.step(now, now)
        self.rows.append(row)  # the plant's log row of this tick (PLANT_COLUMNS)
        frames = [m for m in (state, fb) if m is not None]  # an injected fault may keep either back
        for m in frames:
            m.timestamp = now
        for code, detail in self.rig.events.onsets:
            frames.append(self.rig_proto.encode_fault(code, True, detail))
        for code in self.rig.events.cleared:
            frames.append(self.rig_proto.encode_fault(code, False))
        if self.rig.latched and not self.rig.events.onsets and self.k % 100 == 0:
            frames.append(self.rig_proto.encode_fault(self.rig.guard.code, True))
        self.applied.append(self.rig.torque_nm)
        self.in_flight += [(self.k + self.latency_ticks, m) for m in frames]
        self._sim_tick(now, sim_runs, rig_reads=True)
        self.k += 1

    def _sim_tick(self, now: float, sim_runs: bool, rig_reads: bool = False) -> None:
        arrived = [m for due, m in self.in_flight if due <= self.k]
        self.in_flight = [(due, m) for due, m in self.in_flight if due > self.k]
        self.queued += arrived
        if not sim_runs:
            return
        frames, self.queued = self.queued, []
        for m in frames + self.to_sim:
            m.timestamp = m.timestamp or now
            self.sim.receive(m, now)
        self.to_sim.clear()
        cmd, _ = self.sim.step(self.k * DT, now + DT / 2)
        self.sent.append(cmd)
        self.sim.sent(cmd)  # as the driver does: the bus may echo it
        cmd.timestamp = now + DT / 2
        if rig_reads:
            self.rig.receive(cmd, now + DT / 2, now + DT / 2)
        else:
            self.to_rig_late.append(cmd)

    def run(self, n: int, **kw) -> None:
        """``n`` ticks; ``sim_runs=False`` / ``rig_runs=False`` stall that side."""
        for _ in range(n):
            self.tick(**kw)
