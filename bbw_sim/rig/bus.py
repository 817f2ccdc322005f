"""The CAN bus from configuration: python-can's one ``Bus`` interface, the interface chosen by config.

Public API::

    cfg = load_config(rig="config/rig.yaml")           # bbw_sim.trial: the rig file and its DBC path
    bus = open_bus(cfg.rig, source=cfg.files["rig"])   # can.BusABC; RigError if it cannot open
    proto = load_protocol(cfg, node="Simulator")       # RigProtocol from the DBC the rig config names,
                                                       # checked against the config (rates, torque range)
    path = ci_rig_config_path()                        # the rig config for the bus tools/ci-bus chose

Any python-can interface works (``socketcan``, ``udp_multicast``, ``pcan``,
``kvaser``, ``virtual``...): ``bus.interface``, ``bus.channel``,
``bus.bitrate`` and ``bus.receive_own_messages`` go to :func:`can.Bus`
together with the interface-specific keys in ``bus.extra``.

The ``udp_multicast`` interface is refused unless this process's network
namespace has no interface but the loopback (hw/README.md, "Testing without a
rig"): multicast sent in the machine's own namespace would leave the
machine).  ``tools/ci-bus run -- CMD`` runs CMD in the private ``bbw-ci``
namespace, which has only ``lo``.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import can

from ..config import RIG_NAMES, BusConfig, RigConfig, default_path
from ..errors import RigError
from .protocol import NODE_SIMULATOR, RigProtocol

if TYPE_CHECKING:
    from ..trial import SimConfig

#: python-can's inter-process bus over IP multicast: only where multicast stays local.
UDP_MULTICAST_INTERFACE = "udp_multicast"
#: Keys :func:`open_bus` sets itself; ``bus.extra`` must not repeat them.
_RESERVED_KEYS = ("interface", "channel", "bitrate", "receive_own_messages")

#: Environment set by ``tools/ci-bus run``: which test bus was chosen, and its rig config.
CI_BUS_ENV = "BBW_CI_BUS"
CI_RIG_CONFIG_ENV = "BBW_CI_RIG_CONFIG"
#: The rig config for each ``BBW_CI_BUS`` value.
CI_RIG_CONFIGS = {
    "vcan": default_path("config", RIG_NAMES["ci-vcan"]),
    "udp_multicast": default_path("config", RIG_NAMES["ci"]),
}

#: The only network interface a namespace may have for udp_multicast to be allowed.
LOOPBACK_INTERFACE = "lo"


def load_rig_config(path: str | Path) -> RigConfig:
    """Read and validate a rig YAML file; ConfigError on any problem."""
    from ..config import load

    rig: RigConfig = load(RigConfig, path)
    return rig


#: Relative tolerance when the DBC's cycle times (whole ms) are compared with timing.yaml's rates.
PERIOD_TOLERANCE = 1e-6
#: DBC frame -> the timing.yaml rate its GenMsgCycleTime must equal.
FRAME_RATES = {"MotorCommand": "control_rate_hz", "PedalState": "control_rate_hz", "VisualCue": "display_rate_hz"}


def load_protocol(cfg: SimConfig, node: str = NODE_SIMULATOR) -> RigProtocol:
    """The :class:`RigProtocol` compiled from the DBC the rig config names (``cfg.files["dbc"]``).

    RigError if the DBC is bad, if ``controller.max_torque_nm`` lies beyond what
    MotorCommand can carry, or if the DBC's cycle times disagree with timing.yaml.
    """
    if "dbc" not in cfg.files:
        raise RigError("no rig config: give --rig CONFIG (a rig YAML naming the bus and the DBC)")
    proto = RigProtocol.from_dbc(cfg.files["dbc"], node=node)
    lo, hi = proto.signal_range("MotorCommand", "torque_nm")
    limit = min(hi, -lo)
    name = cfg.rig.name if cfg.rig is not None else "?"
    if cfg.controller.max_torque_nm > limit:
        raise RigError(
            f"rig '{name}': controller.max_torque_nm = {cfg.controller.max_torque_nm} N*m exceeds "
            f"MotorCommand.torque_nm range +-{limit:g} N*m in {proto.path}"
        )
    for frame, key in FRAME_RATES.items():
        rate = getattr(cfg.timing, key)
        period = proto.period_s(frame)
        if abs(period * rate - 1.0) > PERIOD_TOLERANCE:
            raise RigError(
                f"rig DBC {proto.path}: {frame} cycle time {period * 1000:g} ms disagrees with "
                f"{key} = {rate:g} Hz in {cfg.files.get('timing', 'timing.yaml')}"
            )
    return proto


def multicast_stays_local() -> bool:
    """True if this process's network namespace has no interface but the loopback, so IP
    multicast cannot leave the machine (true inside ``bbw-ci``, false in the machine's own)."""
    try:
        names = [name for _, name in socket.if_nameindex()]
    except OSError:
        return False
    return names == [LOOPBACK_INTERFACE]


def _bus_kwargs(bus: BusConfig) -> dict[str, object]:
    clash = [k for k in _RESERVED_KEYS if k in bus.extra]
    if clash:
        raise RigError(f"bus.extra must not repeat {', '.join(clash)}: set them under bus: directly")
    return {
        "interface": bus.interface,
        "channel": bus.channel,
        "bitrate": bus.bitrate,
        "receive_own_messages": bus.receive_own_messages,
        **bus.extra,
    }


#: Interfaces whose receive filters run in the kernel or the adapter: there, the IDs a node
#: receives are passed as ``can_filters``, so unrelated traffic (a flood) never reaches the loop.
#: Elsewhere python-can filters in software after decoding, which saves nothing, and unrelated
#: frames reach the validator, which ignores them cheaply and counts them.
KERNEL_FILTER_INTERFACES = frozenset({"socketcan"})
STANDARD_ID_MASK = 0x7FF


def open_bus(
    rig: RigConfig | BusConfig, *, source: str | Path | None = None, receive_ids: frozenset[int] | None = None
) -> can.BusABC:
    """Open the python-can bus a rig config describes.

    ``receive_ids`` (the frame IDs this node accepts, from the DBC) become
    kernel filters on interfaces in :data:`KERNEL_FILTER_INTERFACES`.
    ``source`` (the YAML path) only improves the error message.  A bus that
    cannot be opened, an unknown interface, or ``udp_multicast`` where
    multicast could leave the machine is one :class:`RigError` line naming the config,
    the interface and the channel.
    """
    bus_cfg = rig.bus if isinstance(rig, RigConfig) else rig
    name = rig.name if isinstance(rig, RigConfig) else None
    where = (
        " ".join(part for part in (f"rig '{name}'" if name else "", f"({source})" if source else "") if part)
        or "bus config"
    )
    what = f"interface '{bus_cfg.interface}', channel '{bus_cfg.channel}'"
    if bus_cfg.interface == UDP_MULTICAST_INTERFACE and not multicast_stays_local():
        raise RigError(
            f"cannot open CAN bus for {where}: {what}: udp_multicast is only allowed in a network namespace "
            f"with nothing but loopback (multicast would leave the machine); run under 'tools/ci-bus run -- ...'"
        )
    try:
        kwargs = _bus_kwargs(bus_cfg)
    except RigError as exc:
        raise RigError(f"cannot open CAN bus for {where}: {what}: {exc}") from None
    if receive_ids and bus_cfg.interface in KERNEL_FILTER_INTERFACES and "can_filters" not in kwargs:
        kwargs["can_filters"] = [
            {"can_id": i, "can_mask": STANDARD_ID_MASK, "extended": False} for i in sorted(receive_ids)
        ]
    try:
        return can.Bus(**kwargs)  # type: ignore[arg-type]
    except can.CanInterfaceNotImplementedError as exc:
        reason = _first_line(exc) or "unknown or unavailable interface"
        raise RigError(
            f"cannot open CAN bus for {where}: {what}: {reason} "
            f"(python-can interfaces: {', '.join(sorted(can.VALID_INTERFACES))})"
        ) from None
    except Exception as exc:  # python-can backends raise OSError, CanError, ValueError, ImportError...
        raise RigError(f"cannot open CAN bus for {where}: {what}: {_first_line(exc) or type(exc).__name__}") from None


def ci_rig_config_path(env: Mapping[str, str] | None = None) -> Path:
    """The rig config for the test bus ``tools/ci-bus run`` chose (``BBW_CI_RIG_CONFIG``, else
    from ``BBW_CI_BUS``); RigError if not running under ``tools/ci-bus run``."""
    env = os.environ if env is None else env
    explicit = env.get(CI_RIG_CONFIG_ENV)
    if explicit:
        return Path(explicit)
    kind = env.get(CI_BUS_ENV)
    if kind not in CI_RIG_CONFIGS:
        raise RigError(
            f"{CI_BUS_ENV}={kind!r}: not running on a test bus; use 'tools/ci-bus run -- CMD' "
            f"(known: {', '.join(CI_RIG_CONFIGS)})"
        )
    return CI_RIG_CONFIGS[kind]


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else ""


def drain(bus: can.BusABC) -> Iterator[can.Message]:
    """Every frame already waiting on ``bus``, without blocking (the start of each control tick)."""
    while True:
        msg = bus.recv(0.0)
        if msg is None:
            return
        yield msg
