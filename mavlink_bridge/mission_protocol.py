"""Compatibility facade: the MAVLink mission protocol's names, from the modules that hold them.

The sans-IO transfer machines used to live in this one file; new code imports from where
each name lives:

- :mod:`.transfer_results` -- Timeouts, RttEstimator, Result and the MAV_MISSION_RESULT codes, Outcome,
  Progress, Output/NOTHING, the vehicle-side events, the GCS ids
- :mod:`.transfer_kinds` -- Kind, MissionKind and MISSION / FENCE / RALLY
- :mod:`.transfer_client` -- TransferClient, the GCS side (upload, download, clear, set current)
- :mod:`.transfer_server` -- TransferServer, the vehicle side of any transfer service
- :mod:`.mission_server` -- MissionServer, validate_mission_item, DEFAULT_MISSION_COMMANDS
"""

from __future__ import annotations

from .mission_server import DEFAULT_MISSION_COMMANDS, MissionServer, validate_mission_item
from .transfer_client import TransferClient
from .transfer_kinds import FENCE, MISSION, RALLY, Kind, MissionKind
from .transfer_results import (GCS_COMPID, GCS_SYSID, MAV_MISSION_RESULT_NAMES, Aborted, Cleared, CurrentSet, Outcome,
                               Output, Progress, Result, RttEstimator, Stored, Timeouts, result_from_ack)
from .transfer_server import TransferServer
# importable from here as before, though not in __all__
from .transfer_results import (ACCEPTED, CANCELLED, DENIED, ERROR, INVALID, INVALID_PARAM1, INVALID_PARAM2,  # noqa: F401
                               INVALID_PARAM5_X, INVALID_PARAM6_Y, INVALID_PARAM7, INVALID_SEQUENCE, NO_SPACE, NOTHING,
                               UINT16_MAX, UNSUPPORTED, UNSUPPORTED_FRAME)

__all__ = ["Timeouts", "RttEstimator", "Result", "Outcome", "Progress", "Output", "Stored", "Cleared", "CurrentSet", "Aborted",
           "Kind", "MissionKind", "MISSION", "FENCE", "RALLY", "TransferClient", "TransferServer", "MissionServer",
           "MAV_MISSION_RESULT_NAMES", "result_from_ack", "validate_mission_item", "DEFAULT_MISSION_COMMANDS",
           "GCS_SYSID", "GCS_COMPID"]
