"""The LEG sequencer as a CANopen master of the valve controllers (canopen's BaseNode402).

At start, before any trigger, it does what Copley's CME2 does over CAN: it writes each drive's
loop gains, current limits and tracking window by SDO from the valve's gains record (the one
`lvvactl tune` writes, as the scenario names it), sets the LEG-trigger mode (0x6060 = -1) and
walks the CiA 402 machine to operation enabled; then it consumes the drives' EMCY (logged in
the report) beside their heartbeats (the sequencer's PeerWatch). Fault resets stay on the
stamped control frame (RPDO3: it names its tick, so it lands on the same tick in lockstep as
in the in-process loop).

The master shares the sequencer's bus and receive loop: no canopen Notifier; the sequencer's
gate gives it the SDO answers (0x580+N) and EMCY (0x080+N), each with its 8 bytes (canopen's
EMCY consumer unpacks exactly 8 and its SDO client a first byte: a shorter frame raised out of
the sequencer), and everything it sends goes through the sequencer's `send` (its own-id check
knows them). An SDO answer comes only while the master configures (it asks nothing else):
one outside that is another client's (ignored, not queued for ever in canopen's client).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import can
import canopen
from canopen.profiles.p402 import BaseNode402

from lvvactl.controller import od_check
from lvvactl.errors import FaultError
from lvvactl.hil.setup import ValveSetup
from lvvactl.protocol import frames, objects
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.enums import EMCY_BASE, SDO_RX_BASE, SDO_TX_BASE
from lvvactl.protocol.receive import Gate

FK = frames.FrameKind
CONFIG_TIMEOUT_S = 30.0
SDO_TIMEOUT_S = 2.0  # canopen's 0.3 s is short for a master not yet under SCHED_FIFO beside
SDO_RETRIES = 3  # two FIFO nodes on two cores (a restarted sequencer joining a running LEG)
FRAME_BYTES = 8  # CiA 301: an SDO frame and an EMCY carry 8 bytes
LOGGED_ERRORS = 10  # the first library errors are logged, all counted
log = logging.getLogger(__name__)


class ConfigFailed(FaultError):
    """A drive refused its configuration (an SDO abort or no answer): one line naming it."""


class _Network(canopen.Network):
    def __init__(self, send: Callable[[can.Message], None], bus: can.BusABC) -> None:
        super().__init__(bus)
        self._send = send

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._send(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False,
                               is_remote_frame=remote))


def gain_writes(setup: ValveSetup) -> list[tuple[int, int, int, str]]:
    """(index, sub, raw value, name) the drive gets from the valve's gains record, in the
    firmware's units (objects.SCALE): the same rounding as the firmware's own start values,
    so a drive already holding these gains is left exactly as it was."""
    c = setup.ctrl_consts
    t_peak = c.i2t_budget / max(c.i_peak**2 - c.i_cont**2, 1e-12)
    si = {(0x2110, 0): c.i_peak, (0x2111, 0): c.i_cont, (0x2112, 0): t_peak,
          **{key: getattr(c, const) for key, (const, _) in objects.GAIN_OBJECTS.items()}}
    table = objects.flat()
    out = [(i, s, round(v / objects.SCALE[(i, s)]), table[(i, s)].name)
           for (i, s), v in si.items()]
    out.append((0x2120, 0, round(c.follow_limit / c.enc_res), table[(0x2120, 0)].name))
    return out


class DriveMaster:
    """BaseNode402 masters of the valve controllers, on the sequencer's bus."""

    def __init__(self, send: Callable[[can.Message], None], bus: can.BusABC,
                 setups: list[ValveSetup]) -> None:
        logging.getLogger("canopen.profiles.p402").setLevel(logging.ERROR)  # SDO fallbacks
        self.network = _Network(send, bus)
        self.setups = {s.valve.node: s for s in setups}
        self.drives: dict[int, BaseNode402] = {}
        self.emcy: list[dict] = []
        for n in self.setups:
            nid = frames.controller_node_id(n)
            drive = BaseNode402(nid, od_check.load(nid))
            drive.sdo.RESPONSE_TIMEOUT, drive.sdo.MAX_RETRIES = SDO_TIMEOUT_S, SDO_RETRIES
            self.network.add_node(drive)
            drive.emcy.add_callback(lambda e, n=n: self._on_emcy(n, e))
            self.drives[n] = drive
        ids = [frames.controller_node_id(n) for n in self.setups]
        self.rx_ids = frozenset({SDO_TX_BASE + i for i in ids} | {EMCY_BASE + i for i in ids})
        # the default SDO channel's requests to each drive: ours, but any client may use the
        # channel (CiA 301: a scanner, a tool beside the master), so another's is no forgery
        self.sdo_request_ids = frozenset(SDO_RX_BASE + i for i in ids)
        self.own_ids = self.sdo_request_ids | {frames.frame_id(FK.CONTROLWORD, n)
                                               for n in self.setups}
        self.configured: dict[int, dict] = {}
        self.configuring = False  # SDO requests of ours may be open
        self.library_errors = 0  # what canopen raised on a checked frame (logged, not fatal)
        self.counters: FrameCounters | None = None

    def listen(self, gate: Gate, counters: FrameCounters) -> None:
        """Take the drives' SDO answers and EMCY from the sequencer's gate."""
        self.counters = counters
        ids = [frames.controller_node_id(n) for n in self.setups]
        gate.listen([SDO_TX_BASE + i for i in ids], FRAME_BYTES, self._take_sdo)
        gate.listen([EMCY_BASE + i for i in ids], FRAME_BYTES, self._take)

    def _take_sdo(self, msg: can.Message) -> int:
        if not self.configuring:
            assert self.counters is not None
            self.counters.ignored += 1  # an answer to another client: nothing of ours is open
            return 0
        return self._take(msg)

    def _take(self, msg: can.Message) -> int:
        """A checked frame to canopen: accepted, or, should it raise all the same, counted
        (`out_of_range`) and logged."""
        assert self.counters is not None
        try:
            self.notify(msg)
        except Exception as exc:  # noqa: BLE001 (canopen's own, on a frame we passed)
            self.library_errors += 1
            self.counters.reject("out_of_range")
            if self.library_errors <= LOGGED_ERRORS:
                log.warning("canopen raised on 0x%03X %s: %s: %s", msg.arbitration_id,
                            bytes(msg.data).hex(), type(exc).__name__, exc)
            return 0
        self.counters.accepted += 1
        return 0

    def _on_emcy(self, valve: int, e: canopen.emcy.EmcyError) -> None:
        if len(self.emcy) < 1000:
            self.emcy.append({"valve": valve, "code": f"0x{e.code:04X}", "register": e.register,
                              "time": e.timestamp})

    def notify(self, msg: can.Message) -> None:
        self.network.notify(msg.arbitration_id, bytes(msg.data), msg.timestamp)

    def configure(self) -> None:
        """Each drive: gains by SDO, LEG-trigger mode, walk to operation enabled (by SDO:
        controlword 0x6040, statusword 0x6041). ConfigFailed naming the drive and object."""
        self.configuring = True
        try:
            self._configure()
        finally:
            self.configuring = False

    def _configure(self) -> None:
        for n, drive in self.drives.items():
            name = f"controller 0x{drive.id:02X}"
            written = {}
            for index, sub, raw, what in gain_writes(self.setups[n]):
                try:
                    var = drive.sdo[index] if sub == 0 else drive.sdo[index][sub]
                    var.raw = raw
                except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                    raise ConfigFailed(f"{name}: object 0x{index:04X}"
                                       f"{f' sub {sub}' if sub else ''} ({what}) = {raw}: "
                                       f"{exc}") from None
                written[f"0x{index:04X}.{sub}"] = raw
            try:
                drive.sdo[0x6060].raw = objects.MODE_LEG_TRIGGER
                sw = drive.sdo[0x6041].raw
                faulted = sw & 0x4F in (0x08, 0x0F)  # fault, fault reaction active
                if not faulted:  # a fault is the stamped reset's, which reports its cause
                    for cw in self._walk(sw):
                        drive.sdo[0x6040].raw = cw
                    sw = drive.sdo[0x6041].raw
            except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                raise ConfigFailed(f"{name}: CiA 402 walk: {exc}") from None
            if not faulted and sw & 0x6F != 0x27:
                raise ConfigFailed(f"{name}: not in operation enabled after the walk "
                                   f"(statusword 0x{sw:04X})")
            self.configured[n] = {"written": written, "statusword": sw, "in_fault": faulted,
                                  "mode": drive.sdo[0x6061].raw}

    @staticmethod
    def _walk(sw: int) -> list[int]:
        """Controlwords from the state `sw` says to operation enabled."""
        if sw & 0x6F == 0x27:
            return []
        if sw & 0x6F == 0x07:  # quick stop active
            return [0x0F]
        return [0x06, 0x07, 0x0F]

    def configure_while(self, pump: Callable[[], None]) -> None:
        """`configure()` in a worker while `pump()` (the sequencer's receive loop) feeds the
        answers in; raises what the worker raised."""
        error: list[BaseException] = []

        def work() -> None:
            try:
                self.configure()
            except BaseException as exc:  # noqa: BLE001 (handed to the loop's thread)
                error.append(exc)

        worker = threading.Thread(target=work, name="canopen-config", daemon=True)
        worker.start()
        t_end = time.perf_counter() + CONFIG_TIMEOUT_S
        while worker.is_alive():
            if time.perf_counter() > t_end:
                raise ConfigFailed(f"drive configuration took over {CONFIG_TIMEOUT_S:g} s")
            pump()
        if error:
            raise error[0]

    def report(self) -> dict:
        return {"configured": self.configured, "emcy": self.emcy,
                "library_errors": self.library_errors}
