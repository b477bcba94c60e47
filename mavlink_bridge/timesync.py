"""Clock alignment between the ground station and a vehicle: the TIMESYNC protocol, GCS side.

MAVLink's TIMESYNC (common.xml, msg 111): a request carries ``tc1 = 0`` and
``ts1 = sender time [ns]``; the receiver answers with ``tc1 = its own time [ns]`` and
``ts1`` echoed.  PX4 and ArduPilot answer with their boot clock; the emulated vehicle
answers with its simulated time (seconds since boot x 1e9).

:class:`TimesyncOp` is a sans-IO operation (``start``/``receive``/``tick``, ``deadline``,
``outcome``) that :class:`mavlink_bridge.link.GroundStation` runs like a transfer.  It sends
``samples`` requests ``interval_s`` apart (ts1 = the GCS clock in ns), matches each reply by
its echoed ts1, and for each computes, in the vehicle's clock,

    offset = tc1 - rate * (t_send + t_receive) / 2,       rtt = t_receive - t_send,

i.e. the vehicle's time minus the GCS time at the midpoint of the round trip (``rate``
is how many vehicle seconds pass per GCS second: 1 for a real vehicle, the speedup for
an emulated one on a fast clock).  The sample with the smallest round trip wins (NTP's
rule: its midpoint assumption errs by at most rtt / 2).  The result is a :class:`ClockMap`
``vehicle_s = offset_s + rate * gcs_s``, which the offboard streamer uses to compute
each setpoint for the vehicle time at which it is sent.  A vehicle's own TIMESYNC
requests (tc1 = 0) are answered with the GCS time, as ground stations do.

:class:`ClockTracker` is the same exchange run for good, as a component that lives on
another's clock does it (the payload component on its autopilot's, :mod:`.payload`): a
request every ``interval_s`` (the first ``window`` of them ``fast_interval_s`` apart, so the
map is good within a second of start), and the map of the best of the last ``window``
replies.  Each sample bounds the true offset to ``offset +- rate x rtt / 2``, a bound that
widens by ``drift`` (clock-rate tolerance, s/s) per second of the sample's age; the best is
the sample with the tightest bound now (NTP's rule with its dispersion: the smallest round
trip, unless it is old).  A sample whose bound does not meet the current best's (plus
``slack_s``) means the peer's clock jumped, and the window starts again from it: a reset (``stats["resets"]``)
when it went back or ahead (it rebooted), a stall (``stats["stalls"]``) when it only fell behind (a simulator
starved of CPU, which never catches up: the same clock, re-anchored).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import dialect
from .mission_protocol import NOTHING, Outcome, Output, Result, Timeouts

__all__ = ["ClockMap", "TimesyncSample", "TimesyncResult", "TimesyncOp", "ClockTracker", "DriftTracker"]


@dataclass(frozen=True)
class ClockMap:
    """``vehicle_s = offset_s + rate * gcs_s`` (seconds; ``rate`` vehicle seconds per GCS second)."""

    offset_s: float = 0.0
    rate: float = 1.0

    def vehicle_s(self, gcs_s: float) -> float:
        return self.offset_s + self.rate * gcs_s

    def gcs_s(self, vehicle_s: float) -> float:
        return (vehicle_s - self.offset_s) / self.rate


@dataclass(frozen=True)
class TimesyncSample:
    """One round trip: GCS send/receive times [s], the vehicle's tc1 [s], offset and RTT [s]."""

    sent_s: float
    received_s: float
    vehicle_s: float
    offset_s: float

    @property
    def rtt_s(self) -> float:
        return self.received_s - self.sent_s


@dataclass(frozen=True)
class TimesyncResult:
    """The best sample's offset and round trip, plus every sample (see the module docstring)."""

    offset_s: float
    rtt_s: float
    rate: float
    samples: tuple

    @property
    def clock(self) -> ClockMap:
        return ClockMap(self.offset_s, self.rate)

    @property
    def uncertainty_s(self) -> float:
        """Bound on the offset's error from the midpoint assumption, in vehicle seconds: rate x rtt / 2."""
        return self.rate * self.rtt_s / 2.0

    def to_dict(self) -> dict:
        return {"offset_s": self.offset_s, "rtt_s": self.rtt_s, "rate": self.rate,
                "uncertainty_s": self.uncertainty_s, "samples": len(self.samples)}


class TimesyncOp:
    """TIMESYNC requests to one vehicle until ``samples`` replies (or the last one timed out)."""

    step = "waiting for TIMESYNC replies"

    def __init__(self, target, *, samples: int = 10, interval_s: float = 0.05, reply_timeout_s: float = 1.0,
                 rate: float = 1.0, min_samples: int = 1, timeouts: Timeouts = Timeouts()):
        if samples < 1 or min_samples < 1 or min_samples > samples:
            raise ValueError(f"samples: got {samples} (min {min_samples}); allowed: 1 <= min_samples <= samples")
        if not (rate > 0 and math.isfinite(rate)):
            raise ValueError(f"rate: got {rate}; allowed: > 0")
        self.target = (int(target[0]), int(target[1]))
        self.n, self.interval_s, self.reply_timeout_s = int(samples), float(interval_s), float(reply_timeout_s)
        self.rate, self.min_samples = float(rate), int(min_samples)
        self.timeouts = timeouts
        self.label = "timesync"
        self.deadline: float | None = None
        self.heard = False
        self.outcome: Outcome | None = None
        self.result: TimesyncResult | None = None
        self._sent: dict[int, float] = {}  # ts1 ns -> GCS send time s
        self._samples: list[TimesyncSample] = []
        self._next_send = 0.0
        self._n_sent = 0
        self._started = False
        self._m = dialect.load()

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def _request(self, now: float):
        ts1 = int(round(now * 1e9))
        while ts1 in self._sent:  # the clock did not move between two requests
            ts1 += 1
        self._sent[ts1] = now
        self._n_sent += 1
        self._next_send = now + self.interval_s
        self.deadline = self._next_send if self._n_sent < self.n else now + self.reply_timeout_s
        return self._m.MAVLink_timesync_message(0, ts1)

    def start(self, now: float) -> Output:
        if self._started:
            return NOTHING
        self._started = True
        return Output(send=(self._request(now),))

    def receive(self, msg, now: float) -> Output:
        if self.done or not self._started or msg.get_type() != "TIMESYNC":
            return NOTHING
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return NOTHING
        if int(msg.tc1) == 0:  # the vehicle's own request: answer with our clock
            return Output(send=(self._m.MAVLink_timesync_message(int(round(now * 1e9)), int(msg.ts1)),), handled=True)
        sent = self._sent.pop(int(msg.ts1), None)
        if sent is None:  # not ours, or a duplicate
            return NOTHING
        self.heard = True
        vehicle_s = int(msg.tc1) / 1e9
        self._samples.append(TimesyncSample(sent, now, vehicle_s, vehicle_s - self.rate * (sent + now) / 2.0))
        if len(self._samples) >= self.n:
            return self._finish()
        return Output(handled=True)

    def tick(self, now: float) -> Output:
        if not self._started:
            return self.start(now)
        if self.done:
            return NOTHING
        if self._n_sent < self.n and now >= self._next_send:
            return Output(send=(self._request(now),))
        if self._n_sent >= self.n and now >= self.deadline:
            return self._finish()
        return NOTHING

    def _finish(self) -> Output:
        self.deadline = None
        if len(self._samples) < self.min_samples:
            self.outcome = Outcome(self.label, Result.TIMEOUT, self.step,
                                   f"{len(self._samples)} of {self.n} requests answered (need {self.min_samples})",
                                   heard=self.heard, target=self.target)
        else:
            best = min(self._samples, key=lambda s: s.rtt_s)
            self.result = TimesyncResult(best.offset_s, best.rtt_s, self.rate, tuple(self._samples))
            self.outcome = Outcome(self.label, Result.SUCCESS, self.step,
                                   f"offset {best.offset_s:.6f} s, rtt {1e3 * best.rtt_s:.3f} ms, "
                                   f"{len(self._samples)}/{self.n} replies", heard=True, target=self.target)
        return Output(done=self.outcome, handled=True)


class ClockTracker:
    """Continuous TIMESYNC with one peer (module docstring): sans-IO, ``now`` is the local clock in seconds.

    ``request(now)`` -> a TIMESYNC request when one is due (else None; ``next_request_s`` says
    when); ``receive(msg, now)`` -> the :class:`TimesyncSample` of a reply from ``target`` to one
    of our requests (None for anything else: the caller answers the peer's own requests);
    ``clock`` -> the :class:`ClockMap` of the best sample of the window (None before the first).
    """

    def __init__(self, target, *, interval_s: float = 1.0, fast_interval_s: float = 0.1, window: int = 8,
                 rate: float = 1.0, reply_timeout_s: float = 5.0, drift: float = 1e-4, slack_s: float = 1e-3):
        if window < 1 or not (0 < fast_interval_s <= interval_s) or not (reply_timeout_s > 0):
            raise ValueError(f"ClockTracker: window {window}, intervals {fast_interval_s}/{interval_s} s, reply "
                             f"timeout {reply_timeout_s} s; allowed: window >= 1, 0 < fast_interval_s <= interval_s, "
                             "reply_timeout_s > 0")
        if not (rate > 0 and math.isfinite(rate)) or drift < 0 or slack_s < 0:
            raise ValueError(f"ClockTracker: rate {rate}, drift {drift}, slack_s {slack_s}; allowed: rate > 0, "
                             "drift >= 0, slack_s >= 0")
        self.target = (int(target[0]), int(target[1]))
        self.interval_s, self.fast_interval_s, self.window = float(interval_s), float(fast_interval_s), int(window)
        self.rate, self.reply_timeout_s = float(rate), float(reply_timeout_s)
        self.drift, self.slack_s = float(drift), float(slack_s)
        self.next_request_s = -math.inf
        self.samples: list[TimesyncSample] = []  # the window, oldest first
        self.best: TimesyncSample | None = None
        self.stats = {"requests": 0, "replies": 0, "resets": 0, "stalls": 0, "expired": 0}
        self._sent: dict[int, float] = {}  # ts1 ns -> local send time s
        self._m = dialect.load()

    @property
    def clock(self) -> ClockMap | None:
        return None if self.best is None else ClockMap(self.best.offset_s, self.rate)

    @property
    def rtt_s(self) -> float | None:
        return None if self.best is None else self.best.rtt_s

    def request(self, now: float):
        """A TIMESYNC request if one is due at ``now`` (None otherwise)."""
        if now < self.next_request_s:
            return None
        for ts1 in [k for k, sent in self._sent.items() if now - sent > self.reply_timeout_s]:
            del self._sent[ts1]
            self.stats["expired"] += 1
        ts1 = int(round(now * 1e9))
        while ts1 in self._sent:  # the clock did not move between two requests
            ts1 += 1
        self._sent[ts1] = now
        self.stats["requests"] += 1
        fast = self.stats["requests"] < self.window and len(self.samples) < self.window
        self.next_request_s = now + (self.fast_interval_s if fast else self.interval_s)
        return self._m.MAVLink_timesync_message(0, ts1)

    def receive(self, msg, now: float) -> TimesyncSample | None:
        if msg.get_type() != "TIMESYNC" or int(msg.tc1) == 0 or (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return None
        sent = self._sent.pop(int(msg.ts1), None)
        if sent is None:  # not ours, a duplicate or too late
            return None
        peer_s = int(msg.tc1) / 1e9
        sample = TimesyncSample(sent, now, peer_s, peer_s - self.rate * (sent + now) / 2.0)
        self.stats["replies"] += 1
        self._add(sample)
        return sample

    def _add(self, sample: TimesyncSample) -> None:
        best = self.best
        if best is not None:
            allowed = self.rate * (best.rtt_s + sample.rtt_s) / 2.0 + self.drift * abs(sample.received_s - best.received_s)
            if abs(sample.offset_s - best.offset_s) > allowed + self.slack_s:  # the two bounds do not meet: a jump
                # back in time or ahead of any rate: a new clock (the peer rebooted); only behind while still
                # counting forward: the same clock that lost time (a simulator starved of CPU does not catch up)
                rebooted = sample.vehicle_s + self.slack_s < self.samples[-1].vehicle_s if self.samples else True
                self.stats["resets" if rebooted or sample.offset_s > best.offset_s else "stalls"] += 1
                self.samples = []
        self.samples = (self.samples + [sample])[-self.window:]
        self.best = min(self.samples, key=lambda s: self.error_bound_s(s, sample.received_s))

    def error_bound_s(self, sample: TimesyncSample, now: float) -> float:
        """How far ``sample``'s offset may be off at ``now``: half its round trip, plus ``drift`` x its age
        (NTP's dispersion: an older sample has had time to drift, so a fresh one a little slower may be better)."""
        return self.rate * sample.rtt_s / 2.0 + self.drift * abs(now - sample.received_s)


class DriftTracker:
    """Keeps a :class:`ClockMap` -- offset *and rate* -- current during a long operation (a setpoint stream of a minute or more).

    A vehicle's clock does not run at exactly the rate the GCS assumes: a real autopilot's crystal
    drifts by ppm, and a SITL asked to run ``--speedup 4`` runs slower whenever its machine is busy.
    The tracker sends a TIMESYNC request every ``interval_s`` (GCS seconds; :meth:`request`), takes
    each reply (:meth:`receive`) as a sample ``vehicle = offset + rate * midpoint`` and refits offset
    and rate by least squares over the last ``window`` samples whose round trip is within 1.5 x the
    best one + 1 ms (NTP's rule: short round trips carry the truth).  With fewer than 3 good samples
    it only shifts the offset.  ``max_step_s``: the largest jump an update made in the vehicle time
    of "now" (a measure of how wrong the map had become); ``samples``: replies used.
    """

    def __init__(self, clock: ClockMap, *, interval_s: float = 0.5, window: int = 40, rate_tolerance: float = 0.3):
        self.clock = clock
        self.nominal_rate = float(clock.rate)
        self.interval_s, self.window, self.rate_tolerance = float(interval_s), int(window), float(rate_tolerance)
        self._sent: dict[int, float] = {}
        self._samples: list[tuple[float, float, float]] = []  # (midpoint gcs s, vehicle s, rtt s)
        self._next = -math.inf
        self.samples = 0
        self.max_step_s = 0.0
        self._m = dialect.load()

    @property
    def deadline(self) -> float:
        return self._next

    def request(self, now: float):
        """A TIMESYNC request if one is due (else None)."""
        if now < self._next:
            return None
        self._next = now + self.interval_s
        ts1 = int(round(now * 1e9))
        while ts1 in self._sent:
            ts1 += 1
        self._sent[ts1] = now
        if len(self._sent) > 64:  # replies that never came
            for k in sorted(self._sent)[:-32]:
                del self._sent[k]
        return self._m.MAVLink_timesync_message(0, ts1)

    def receive(self, msg, now: float) -> bool:
        """Take a TIMESYNC reply (tc1 != 0) to one of our requests; True if it updated the clock."""
        if msg.get_type() != "TIMESYNC" or int(msg.tc1) == 0:
            return False
        sent = self._sent.pop(int(msg.ts1), None)
        if sent is None:
            return False
        self._samples = (self._samples + [(0.5 * (sent + now), int(msg.tc1) / 1e9, now - sent)])[-self.window:]
        self.samples += 1
        self._refit(now)
        return True

    def _refit(self, now: float) -> None:
        s = np.array(self._samples)
        good = s[s[:, 2] <= 1.5 * s[:, 2].min() + 1e-3]
        rate = self.clock.rate
        if len(good) >= 3 and np.ptp(good[:, 0]) > 1e-3:
            b, a = np.polyfit(good[:, 0], good[:, 1], 1)
            if abs(b / self.nominal_rate - 1.0) <= self.rate_tolerance:
                rate = float(b)
        offset = float(np.median(good[:, 1] - rate * good[:, 0]))
        new = ClockMap(offset, rate)
        self.max_step_s = max(self.max_step_s, abs(new.vehicle_s(now) - self.clock.vehicle_s(now)))
        self.clock = new
