"""The mission service, GCS side: operations, service-level results and errors.

The transfer machines (:mod:`mavlink_bridge.transfer_client`) report a transfer
:class:`~mavlink_bridge.transfer_results.Result`; this module maps it to a
:class:`MissionResult` with an explicit table (:func:`convert_result`) and raises
:class:`MissionError`, which names the vehicle, the operation and the step.
"""

from __future__ import annotations

import enum

from planner.errors import A2GError

from .items import MAV_MISSION_TYPE_MISSION
from .transfer_client import TransferClient
from .transfer_kinds import MissionKind
from .transfer_results import Outcome, Result

__all__ = ["MissionResult", "MissionError", "convert_result", "upload_op", "download_op", "clear_op",
           "set_current_op"]


class MissionResult(enum.Enum):
    SUCCESS = "success"
    TIMEOUT = "no answer from the vehicle"
    REJECTED = "the vehicle rejected the mission"
    UNSUPPORTED_FRAME = "the vehicle does not support an item's frame"
    UNSUPPORTED_COMMAND = "the vehicle does not support an item's command"
    INVALID_PARAM = "the vehicle rejected an item parameter"
    NO_SPACE = "the mission does not fit the vehicle"
    DENIED = "the vehicle is busy with another ground station or refuses this one"
    CANCELLED = "the transfer was cancelled"
    BUSY = "the vehicle temporarily rejected the command"
    INVALID_INPUT = "the mission is invalid"
    PROTOCOL_ERROR = "the vehicle broke the mission protocol"
    MISMATCH = "the downloaded mission differs from the uploaded one"


_CONVERT = {
    Result.SUCCESS: MissionResult.SUCCESS,
    Result.TIMEOUT: MissionResult.TIMEOUT,
    Result.ERROR: MissionResult.REJECTED,
    Result.UNSUPPORTED_FRAME: MissionResult.UNSUPPORTED_FRAME,
    Result.UNSUPPORTED: MissionResult.UNSUPPORTED_COMMAND,
    Result.NO_SPACE: MissionResult.NO_SPACE,
    Result.INVALID: MissionResult.INVALID_PARAM,
    Result.INVALID_PARAM1: MissionResult.INVALID_PARAM,
    Result.INVALID_PARAM2: MissionResult.INVALID_PARAM,
    Result.INVALID_PARAM3: MissionResult.INVALID_PARAM,
    Result.INVALID_PARAM4: MissionResult.INVALID_PARAM,
    Result.INVALID_PARAM5_X: MissionResult.INVALID_PARAM,
    Result.INVALID_PARAM6_Y: MissionResult.INVALID_PARAM,
    Result.INVALID_PARAM7: MissionResult.INVALID_PARAM,
    Result.INVALID_SEQUENCE: MissionResult.PROTOCOL_ERROR,
    Result.DENIED: MissionResult.DENIED,
    Result.CANCELLED: MissionResult.CANCELLED,
    Result.UNKNOWN_ACK: MissionResult.PROTOCOL_ERROR,
    Result.INVALID_INPUT: MissionResult.INVALID_INPUT,
    Result.PROTOCOL_ERROR: MissionResult.PROTOCOL_ERROR,
    Result.CRC_MISMATCH: MissionResult.MISMATCH,
    Result.BUSY: MissionResult.BUSY,
}


def convert_result(result: Result) -> MissionResult:
    """Transfer result -> mission result (explicit and total: a test checks every member)."""
    return _CONVERT[result]


class MissionError(A2GError):
    """A mission operation failed.  ``vehicle``: who; ``outcome``: the transfer's Outcome."""

    def __init__(self, vehicle: str, outcome: Outcome | None, result: MissionResult | None = None, detail: str = ""):
        self.vehicle = vehicle
        self.outcome = outcome
        self.result = result or convert_result(outcome.result)
        if outcome is not None:
            text = outcome.message() + (f"; {detail}" if detail else "")
        else:
            text = f"{self.result.value}: {detail}"
        super().__init__(f"{vehicle}: {text}")


def upload_op(items, target, mission_type: int = MAV_MISSION_TYPE_MISSION, **kw) -> TransferClient:
    return TransferClient.upload(MissionKind(mission_type), items, target, **kw)


def download_op(target, mission_type: int = MAV_MISSION_TYPE_MISSION, **kw) -> TransferClient:
    return TransferClient.download(MissionKind(mission_type), target, **kw)


def clear_op(target, mission_type: int = MAV_MISSION_TYPE_MISSION, **kw) -> TransferClient:
    return TransferClient.clear(MissionKind(mission_type), target, **kw)


def set_current_op(seq: int, target, **kw) -> TransferClient:
    return TransferClient.set_current(seq, target, **kw)
