"""The onboard flight log: our emulated vehicle writes it, every vehicle's is read the same way (docs/flight-log.md).

One format and one reader for every vehicle: DataFlash ``.BIN`` -- the log ArduPilot
writes onboard -- recorded by our emulator with ArduPilot's message names
(:mod:`sim.flightlog_record`) and read with pymavlink's DFReader, ours and ArduPilot's
alike (:mod:`sim.flightlog_read`), into one :class:`FlightLog` (:mod:`sim.flightlog_types`)
that :mod:`sim.verify` checks; the payload component's beam log the same way
(:mod:`sim.beamlog`).  This module gathers them.
"""

from .beamlog import BeamLog, read_beam_log
from .flightlog_read import behaviour_codes, read_flight_log
from .flightlog_record import MAX_PERIOD_S, RECORD_DTYPE, FlightLogRecorder
from .flightlog_types import AUTOPILOT_ARDUPILOT, AUTOPILOT_EMULATOR, FlightLog, FlightLogError

__all__ = ["FlightLog", "FlightLogError", "FlightLogRecorder", "read_flight_log", "behaviour_codes", "BeamLog",
           "read_beam_log", "RECORD_DTYPE", "MAX_PERIOD_S", "AUTOPILOT_EMULATOR", "AUTOPILOT_ARDUPILOT"]
