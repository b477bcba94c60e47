"""Beamformer tables: entries, their CRC32, the transfer service (both sides).

A UAV's table lists, slot by slot, the complex weight vectors it transmits:
Alice one A2G_BEAM_ROLE_INFORMATION entry (w_a[n]) plus one A2G_BEAM_ROLE_SENSING entry
per sensing beam of R_r[n] (``planner.beams.sensing_beams``, strongest first; none in SC
slots); Jack one A2G_BEAM_ROLE_JAMMING entry (w_j[n]).  Entries are ordered by slot, then
role, then beam index; ``seq`` is the position in that order.

CRC32 of a table (zlib/IEEE polynomial, start 0) runs over the entries in seq order, each
as the 136-byte little-endian record ``<HHBBBB16f16f``: seq, slot, role, beam, target,
n_antennas, re[16], im[16] -- the float32 values the wire carries -- so the GCS and the
vehicle compute it bit-identically.

Transfer: :class:`TableKind` runs on the mission transfer machines
(:mod:`mavlink_bridge.transfer_client`, :mod:`mavlink_bridge.transfer_server`).

Vehicle side (stable API, used by ``sim``)::

    srv = BeamTableServer(sysid=1, compid=1, timeouts=Timeouts(), max_entries=4096)   # alias TableServer
    out = srv.receive(msg, now); out = srv.tick(now)     # as MissionServer
    srv.table -> BeamTable | None (entries, crc32, n_slots, slot_s)
    events: Stored(service="beam table", items=entries, checksum=crc32, ...), Cleared, Aborted

GCS side: :func:`upload_op`, :func:`download_op`, :func:`clear_op` build
:class:`~mavlink_bridge.transfer_client.TransferClient` operations; :class:`BeamTableResult`
and :class:`BeamTableError` are the service-level results.
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from planner.errors import A2GError

from .items import f32
from .transfer_client import TransferClient
from .transfer_kinds import Kind
from .transfer_results import ACCEPTED, INVALID, INVALID_PARAM1, Outcome, Result, Timeouts
from .transfer_server import TransferServer

__all__ = ["ROLE_INFORMATION", "ROLE_JAMMING", "ROLE_SENSING", "ROLE_NAMES", "MAX_ANTENNAS", "NO_TARGET",
           "BeamEntry", "BeamTable", "table_from_plan", "table_crc32", "TableKind", "TABLE", "BeamTableServer", "TableServer", "validate_entry",
           "BeamTableResult", "BeamTableError", "convert_result", "upload_op", "download_op", "clear_op"]

ROLE_INFORMATION, ROLE_JAMMING, ROLE_SENSING = 0, 1, 2
ROLE_NAMES = {0: "information", 1: "jamming", 2: "sensing"}
MAX_ANTENNAS = 16
NO_TARGET = 255
_RECORD = struct.Struct("<HHBBBB16f16f")


def _pad16(values) -> tuple:
    vals = [f32(v) for v in values]
    return tuple(vals + [0.0] * (MAX_ANTENNAS - len(vals)))


@dataclass(frozen=True)
class BeamEntry:
    """One (slot, beam) entry.  ``re``/``im``: 16 float32 values each, zero beyond ``n_antennas``."""

    seq: int
    slot: int
    role: int
    beam: int
    target: int
    n_antennas: int
    re: tuple
    im: tuple

    def __post_init__(self):
        for name in ("seq", "slot", "role", "beam", "target", "n_antennas"):
            object.__setattr__(self, name, int(getattr(self, name)))
        object.__setattr__(self, "re", _pad16(self.re)[:MAX_ANTENNAS])
        object.__setattr__(self, "im", _pad16(self.im)[:MAX_ANTENNAS])

    @classmethod
    def from_weights(cls, seq, slot, role, beam, target, w) -> "BeamEntry":
        w = np.asarray(w, dtype=complex).ravel()
        if not 1 <= w.size <= MAX_ANTENNAS:
            raise ValueError(f"beam of {w.size} antennas; 1..{MAX_ANTENNAS} fit an entry")
        return cls(seq, slot, role, beam, target, w.size, tuple(w.real), tuple(w.imag))

    @property
    def weights(self) -> np.ndarray:
        """The M complex weights (complex128 of the float32 values)."""
        m = self.n_antennas
        return np.array(self.re[:m], dtype=float) + 1j * np.array(self.im[:m], dtype=float)

    def packed(self) -> bytes:
        return _RECORD.pack(self.seq, self.slot, self.role, self.beam, self.target, self.n_antennas,
                            *self.re, *self.im)

    def to_message(self, mav_module, target_system: int, target_component: int):
        return mav_module.MAVLink_a2g_beam_table_entry_message(
            target_system, target_component, self.seq, self.slot, self.role, self.beam, self.target,
            self.n_antennas, list(self.re), list(self.im))

    @classmethod
    def from_message(cls, msg) -> "BeamEntry":
        return cls(msg.seq, msg.slot, msg.role, msg.beam, msg.target, msg.n_antennas, tuple(msg.re), tuple(msg.im))

    def with_seq(self, seq: int) -> "BeamEntry":
        return BeamEntry(seq, self.slot, self.role, self.beam, self.target, self.n_antennas, self.re, self.im)


def table_crc32(entries) -> int:
    """CRC32 of a whole table (module docstring)."""
    crc = 0
    for e in entries:
        crc = zlib.crc32(e.packed(), crc)
    return crc & 0xFFFFFFFF


@dataclass(frozen=True)
class BeamTable:
    """A stored or planned table: entries plus the slot count and slot length it covers."""

    entries: tuple
    n_slots: int = 0
    slot_s: float = 0.0
    mission_crc32: int = 0  # the mission this table belongs to (0: not paired)
    plan_id: int = 0  # the plan of the pair, the same on every vehicle (0: none)

    @property
    def crc32(self) -> int:
        return table_crc32(self.entries)

    @property
    def meta(self) -> dict:
        return {"n_slots": int(self.n_slots), "slot_us": int(round(self.slot_s * 1e6)),
                "mission_crc32": int(self.mission_crc32), "plan_id": int(self.plan_id)}

    def paired(self, mission_crc32: int, plan_id: int) -> "BeamTable":
        """This table bound to a mission (its checksum) and a plan id (see :class:`BeamTableServer`)."""
        return BeamTable(self.entries, self.n_slots, self.slot_s, int(mission_crc32) & 0xFFFFFFFF, int(plan_id) & 0xFFFFFFFF)

    def beams(self, slot: int, role: int) -> np.ndarray:
        """(k, M) complex weights of one role in one slot (k = 0 rows if none)."""
        rows = [e.weights for e in self.entries if e.slot == slot and e.role == role]
        if not rows:
            m = self.entries[0].n_antennas if self.entries else 1
            return np.zeros((0, m), dtype=complex)
        return np.stack(rows)

    def covariance(self, slot: int, role: int) -> np.ndarray:
        """sum_k b_k b_k^H of one role in one slot (e.g. R_r[n] from the sensing beams)."""
        b = self.beams(slot, role)
        return np.einsum("ki,kj->ij", b, b.conj())

    def target(self, slot: int) -> int:
        """Sensing target of a slot (0-based) or -1 for an SC slot."""
        for e in self.entries:
            if e.slot == slot:
                return -1 if e.target == NO_TARGET else e.target
        return -1


def table_from_plan(plan, uav: str) -> BeamTable:
    """The beamformer table of ``uav`` ("alice" or "jack") for a :class:`planner.plan.Plan`."""
    from planner.beams import sensing_beams

    sc = plan.scenario
    if uav not in ("alice", "jack"):
        raise ValueError(f"uav: {uav!r}; allowed: 'alice', 'jack'")
    entries = []
    for i in range(plan.n_slots):
        slot = i + 1
        tgt = int(plan.targets[i])
        tgt = NO_TARGET if tgt < 0 else tgt
        if uav == "alice":
            entries.append(BeamEntry.from_weights(len(entries), slot, ROLE_INFORMATION, 0, tgt, plan.w_a[i]))
            for k, b in enumerate(sensing_beams(plan.R_r[i])):
                entries.append(BeamEntry.from_weights(len(entries), slot, ROLE_SENSING, k, tgt, b))
        else:
            entries.append(BeamEntry.from_weights(len(entries), slot, ROLE_JAMMING, 0, tgt, plan.w_j[i]))
    return BeamTable(tuple(entries), sc.n_slots, float(sc.dt_s))


# --- transfer kind -------------------------------------------------------------------------------
class TableKind(Kind):
    """A2G_BEAM_TABLE_* messages on the mission-protocol machines."""

    service = "beam table"
    names = {"count": "A2G_BEAM_TABLE_COUNT", "request": "A2G_BEAM_TABLE_REQUEST", "item": "A2G_BEAM_TABLE_ENTRY",
             "ack": "A2G_BEAM_TABLE_ACK", "request_list": "A2G_BEAM_TABLE_REQUEST_LIST",
             "clear": "A2G_BEAM_TABLE_CLEAR_ALL"}
    _ROLES = {v: k for k, v in names.items()}

    def classify(self, msg):
        role = self._ROLES.get(msg.get_type())
        return None if role is None else (role, 0)

    def checksum(self, items) -> int:
        return table_crc32(items)

    def count(self, m, tgt, n, checksum=0, meta=None, mission_type=None):
        meta = meta or {}
        return m.MAVLink_a2g_beam_table_count_message(tgt[0], tgt[1], n, checksum, int(meta.get("n_slots", 0)),
                                                      int(meta.get("slot_us", 0)), int(meta.get("mission_crc32", 0)),
                                                      int(meta.get("plan_id", 0)))

    def request(self, m, tgt, seq, mission_type=None, legacy=False):
        return m.MAVLink_a2g_beam_table_request_message(tgt[0], tgt[1], seq)

    def item(self, m, tgt, item, legacy=False):
        return item.to_message(m, tgt[0], tgt[1])

    def ack(self, m, tgt, code, count=0, checksum=0, mission_type=None):
        return m.MAVLink_a2g_beam_table_ack_message(tgt[0], tgt[1], code, count, checksum)

    def request_list(self, m, tgt, mission_type=None):
        return m.MAVLink_a2g_beam_table_request_list_message(tgt[0], tgt[1])

    def clear(self, m, tgt, mission_type=None):
        return m.MAVLink_a2g_beam_table_clear_all_message(tgt[0], tgt[1])

    def parse_item(self, msg):
        return BeamEntry.from_message(msg)

    def count_of(self, msg):
        return int(msg.count), int(msg.crc32), {"n_slots": int(msg.n_slots), "slot_us": int(msg.slot_us),
                                                "mission_crc32": int(getattr(msg, "mission_crc32", 0) or 0),
                                                "plan_id": int(getattr(msg, "plan_id", 0) or 0)}

    def ack_code(self, msg) -> int:
        return int(msg.result)

    def ack_checksum(self, msg) -> int:
        return int(msg.crc32)

    def is_legacy(self, msg) -> bool:
        return False

    # end-to-end checks
    def check_upload_ack(self, msg, items, checksum) -> str:
        if int(msg.crc32) != checksum or int(msg.count) != len(items):
            return (f"vehicle stored {int(msg.count)} entries with CRC32 {int(msg.crc32):08x}; sent {len(items)} "
                    f"with CRC32 {checksum:08x}")
        return ""

    def check_received(self, items, expected_crc, meta) -> str:
        crc = table_crc32(items)
        if expected_crc and crc != expected_crc:
            return f"received entries have CRC32 {crc:08x}, the GCS announced {expected_crc:08x}"
        return ""


TABLE = TableKind()


def validate_entry(entry: BeamEntry) -> int:
    """MAV_MISSION_RESULT for one received entry (0 = accepted)."""
    if entry.role not in ROLE_NAMES:
        return INVALID_PARAM1
    if not 1 <= entry.n_antennas <= MAX_ANTENNAS:
        return INVALID
    vals = entry.re + entry.im
    if not all(math.isfinite(v) for v in vals):
        return INVALID
    if any(v != 0.0 for v in entry.re[entry.n_antennas:] + entry.im[entry.n_antennas:]):
        return INVALID
    return ACCEPTED


class BeamTableServer(TransferServer):
    """Vehicle side of the beamformer-table transfer (see the module docstring).

    **Pairs** (:meth:`pair_with` a :class:`~mavlink_bridge.mission_server.MissionServer`): a mission
    and its table become current together or not at all.  A table uploaded with a
    ``mission_crc32`` other than the current mission's is *staged*; when a mission with that
    checksum is stored, both become current at once; any other mission (or a clear) drops the
    staged table, and drops a current table that belonged to another mission -- so the vehicle
    never flies a new mission with an old table.  A table uploaded without ``mission_crc32``
    (0, third-party tools) is current at once, as before.  :attr:`plan_id` is the plan of the
    current pair (0: none), readable with a table download.
    """

    def __init__(self, sysid: int, compid: int = 1, *, max_entries: int = 4096, timeouts: Timeouts = Timeouts(),
                 clear_allowed=None):
        super().__init__(TABLE, sysid, compid, mission_types=(0,), validate=validate_entry, max_items=max_entries,
                         timeouts=timeouts, clear_allowed=clear_allowed)
        self._mission_crc: int | None = None  # None: not paired with a mission server
        self.staged: BeamTable | None = None

    def pair_with(self, mission_server) -> "BeamTableServer":
        self._mission_crc = mission_server.checksum(0)
        mission_server.on_mission_stored(self.mission_stored)
        return self

    def _store(self, mission_type, items, meta) -> int:
        want = int(meta.get("mission_crc32", 0) or 0)
        if items and want and self._mission_crc is not None and want != self._mission_crc:
            self.staged = _table(tuple(items), meta)  # waits for its mission
            return self.kind.checksum(items)
        self.staged = None
        return super()._store(mission_type, items, meta)

    def mission_stored(self, checksum: int) -> None:
        """The paired mission server stored a mission with this checksum (0: cleared)."""
        self._mission_crc = int(checksum)
        staged, self.staged = self.staged, None
        if staged is not None and checksum and staged.mission_crc32 == checksum:
            super()._store(0, staged.entries, staged.meta)
        else:
            current = self.table
            if current is not None and current.mission_crc32 and current.mission_crc32 != checksum:
                super()._store(0, (), {})

    @property
    def plan_id(self) -> int:
        return int(self.meta(0).get("plan_id", 0) or 0) if self.items(0) else 0

    @property
    def table(self) -> BeamTable | None:
        entries = self.items(0)
        if not entries:
            return None
        return _table(entries, self.meta(0))

    @property
    def crc32(self) -> int:
        return self.checksum(0)


TableServer = BeamTableServer  # short alias (sim/vehicle.py imports this name)


def _table(entries, meta) -> BeamTable:
    return BeamTable(tuple(entries), int(meta.get("n_slots", 0)), int(meta.get("slot_us", 0)) / 1e6,
                     int(meta.get("mission_crc32", 0) or 0), int(meta.get("plan_id", 0) or 0))


# --- GCS side, service level ---------------------------------------------------------------------
def upload_op(table: BeamTable, target, **kw) -> TransferClient:
    return TransferClient.upload(TABLE, table.entries, target, meta=table.meta, **kw)


def download_op(target, **kw) -> TransferClient:
    return TransferClient.download(TABLE, target, **kw)


def clear_op(target, **kw) -> TransferClient:
    return TransferClient.clear(TABLE, target, **kw)


class BeamTableResult(enum.Enum):
    SUCCESS = "success"
    TIMEOUT = "no answer from the vehicle"
    REJECTED = "the vehicle rejected the table"
    NO_SPACE = "the table does not fit the vehicle"
    DENIED = "the vehicle is busy with another ground station"
    CANCELLED = "the transfer was cancelled"
    CRC_MISMATCH = "the table's CRC32 differs between ground station and vehicle"
    INVALID_INPUT = "the table is invalid"
    PROTOCOL_ERROR = "the vehicle broke the table protocol"
    MISMATCH = "the downloaded table differs from the uploaded one"


_CONVERT = {
    Result.SUCCESS: BeamTableResult.SUCCESS,
    Result.TIMEOUT: BeamTableResult.TIMEOUT,
    Result.ERROR: BeamTableResult.REJECTED,
    Result.UNSUPPORTED_FRAME: BeamTableResult.REJECTED,
    Result.UNSUPPORTED: BeamTableResult.REJECTED,
    Result.NO_SPACE: BeamTableResult.NO_SPACE,
    Result.INVALID: BeamTableResult.REJECTED,
    Result.INVALID_PARAM1: BeamTableResult.REJECTED,
    Result.INVALID_PARAM2: BeamTableResult.REJECTED,
    Result.INVALID_PARAM3: BeamTableResult.REJECTED,
    Result.INVALID_PARAM4: BeamTableResult.REJECTED,
    Result.INVALID_PARAM5_X: BeamTableResult.REJECTED,
    Result.INVALID_PARAM6_Y: BeamTableResult.REJECTED,
    Result.INVALID_PARAM7: BeamTableResult.REJECTED,
    Result.INVALID_SEQUENCE: BeamTableResult.PROTOCOL_ERROR,
    Result.DENIED: BeamTableResult.DENIED,
    Result.CANCELLED: BeamTableResult.CANCELLED,
    Result.UNKNOWN_ACK: BeamTableResult.PROTOCOL_ERROR,
    Result.INVALID_INPUT: BeamTableResult.INVALID_INPUT,
    Result.PROTOCOL_ERROR: BeamTableResult.PROTOCOL_ERROR,
    Result.CRC_MISMATCH: BeamTableResult.CRC_MISMATCH,
    Result.BUSY: BeamTableResult.DENIED,
}


def convert_result(result: Result) -> BeamTableResult:
    """Transfer result -> service result (explicit, total)."""
    return _CONVERT[result]


class BeamTableError(A2GError):
    """A beamformer-table operation failed.  ``result``, ``vehicle``, ``outcome`` describe it."""

    def __init__(self, vehicle: str, outcome: Outcome | None, result: BeamTableResult | None = None, detail: str = ""):
        self.vehicle = vehicle
        self.outcome = outcome
        self.result = result or convert_result(outcome.result)
        text = outcome.message() if outcome is not None else detail
        if outcome is not None and detail:
            text += f"; {detail}"
        super().__init__(f"{vehicle}: {text}" if outcome is not None else f"{vehicle}: {self.result.value}: {detail}")
