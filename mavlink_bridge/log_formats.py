"""The DataFlash messages our components write: one schema, shared by the writers and the readers.

Names, layouts, units and type ids follow ArduCopter 4.5's own messages wherever one fits
(so ``mavlogdump.py``, MAVExplorer and our reader treat an emulator log like an ArduPilot
log); ``A2GV`` (emulated vehicle) and ``BEAM``/``PCLK`` (payload) are ours, for what
ArduPilot has no message for.  docs/flight-log.md documents every field.

* :data:`VEHICLE_FORMATS` -- the emulated vehicle's onboard log (:mod:`sim.flightlog`):
  ``MSG``, ``PARM``, ``ORGN`` (log start), ``MODE`` / ``ARM`` (on change), ``POS``
  (estimate), ``SIM2`` (truth), ``A2GV`` (mission item, beam slot, flags, behaviour) at
  the grid rate, ``DSF`` (dropped messages, only when the recorder hit its cap).
* :data:`PAYLOAD_FORMATS` -- the payload component's log (:mod:`mavlink_bridge.payload`):
  ``BEAM`` (every beam switch), ``PCLK`` (its estimate of the autopilot's clock), ``PPOS``
  (the autopilot's position as it heard it), ``PSCH`` (schedule requests), ``PTBL`` (tables
  stored or cleared), ``MSG``.

Flag bits of ``A2GV.Flags``: :data:`A2GV_CRASHED`, :data:`A2GV_FENCE_BREACH`.
"""

from __future__ import annotations

from .dataflash import Format

__all__ = ["MSG", "PARM", "ORGN", "MODE", "ARM", "POS", "SIM2", "A2GV", "DSF", "BEAM", "PCLK", "PPOS", "PSCH", "PTBL",
           "VEHICLE_FORMATS",
           "PAYLOAD_FORMATS", "A2GV_CRASHED", "A2GV_FENCE_BREACH", "ORGN_EKF_ORIGIN", "ORGN_HOME"]

# type ids as ArduCopter 4.5.7 writes them (tools go by name; matching ids only makes the logs look alike)
MSG = Format(59, "MSG", "QZ", "TimeUS,Message", "s-", "F-")
PARM = Format(32, "PARM", "QNff", "TimeUS,Name,Value,Default", "s---", "F---")
ORGN = Format(71, "ORGN", "QBLLe", "TimeUS,Type,Lat,Lng,Alt", "s#DUm", "F-GGB")
MODE = Format(118, "MODE", "QMBB", "TimeUS,Mode,ModeNum,Rsn", "s---", "F---")
ARM = Format(186, "ARM", "QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method", "s----", "F----")
POS = Format(72, "POS", "QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt", "sDUmmm", "FGG000")
#: ArduPilot SITL's true simulator state (columns and layout of its SIM2; units declared, which SITL leaves '?')
SIM2 = Format(252, "SIM2", "Qdddfffff", "TimeUS,PN,PE,PD,VN,VE,VD,As,ASpdU", "smmmnnnn-", "F00000000")
DSF = Format(177, "DSF", "QIHIIII", "TimeUS,Dp,Blk,Bytes,FMn,FMx,FAv", "s--b---", "F--0---")
#: Ours: what ArduPilot has no message for (current mission item, beam slot applied, flags, behaviour code)
A2GV = Format(210, "A2GV", "QHhBB", "TimeUS,Seq,Slot,Flags,Beh", "s----", "F----")
# the payload's (times: the autopilot's boot clock, us; 0 before the payload's first clock sync)
#: a beam switch: from TimeUS on slot Slot (-1 none) of plan Plan applies; T0US the slot clock's t0 (0: cancelled)
BEAM = Format(200, "BEAM", "QhIQ", "TimeUS,Slot,Plan,T0US", "s--s", "F--F")
#: its clock against the autopilot's at a TIMESYNC reply: autopilot minus payload clock, the best sample's round trip
PCLK = Format(201, "PCLK", "QqI", "TimeUS,OffsUS,RttUS", "sss", "FFF")
#: the autopilot's position as the payload heard it (GLOBAL_POSITION_INT; TimeUS its time_boot_ms)
PPOS = Format(202, "PPOS", "QLLf", "TimeUS,Lat,Lng,Alt", "sDUm", "FGG0")
#: a schedule request (A2G_BEAM_SCHEDULE) and its MAV_RESULT
PSCH = Format(203, "PSCH", "QIQIHB", "TimeUS,Plan,T0US,SlotUS,NSlot,Res", "s-ss--", "F-FF--")
#: a beam table stored or cleared: plan, mission CRC32, table CRC32, entries, slots, slot length
PTBL = Format(204, "PTBL", "QIIIHHI", "TimeUS,Plan,MCrc,Crc,NEnt,NSlot,SlotUS", "s-----s", "F-----F")

VEHICLE_FORMATS = (MSG, PARM, ORGN, MODE, ARM, POS, SIM2, A2GV, DSF)
PAYLOAD_FORMATS = (BEAM, PCLK, PPOS, PSCH, PTBL, MSG)

A2GV_CRASHED = 0x01  # the vehicle has crashed (from the crash on)
A2GV_FENCE_BREACH = 0x02  # armed, airborne and outside its geofence at that instant
ORGN_EKF_ORIGIN = 0  # ORGN.Type: the EKF origin (the frame of POS.RelOriginAlt, XKF1)
ORGN_HOME = 1  # ORGN.Type: home (POS.RelHomeAlt)
