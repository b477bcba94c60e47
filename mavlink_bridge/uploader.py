"""Upload a whole plan -- mission and beamformer table per UAV -- and verify it.

For every vehicle, concurrently: upload the mission, upload the table, download both
back and compare.  Verify passes when the downloaded mission equals the uploaded one
within tolerance (degE7 +-1, floats to float32 precision, frames 3 ~ 6, seq 0 ignored
with home-at-seq-0 since the vehicle reports its own home there) and the downloaded
table has the uploaded CRC32 and identical entries.

This is the one GCS path for plans: `a2g-isac upload` calls :func:`upload_plan` with its
own links; `a2g-isac run` and `a2g-isac fly` pass their :class:`GroundStation` (``gs=``,
links named by the UAV name or the target's label), so telemetry keeps flowing to them;
`fly`, which flies an already-uploaded plan, runs it with ``upload=False`` (download and
compare only: the vehicles must hold this very plan).  :func:`open_links` opens the
links the same way for all three.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field, replace

from planner.errors import A2GError

from .beam_table import BeamTable, BeamTableError, download_op as table_download_op, table_from_plan
from .beam_table import upload_op as table_upload_op
from .items import compare_items
from .link import GroundStation, JobResult, VehicleLink
from .mission import MissionError, download_op, upload_op
from .mission_encoding import encode_mission, uav_names
from .mission_protocol import Timeouts

__all__ = ["plan_targets", "VehicleTarget", "Payload", "VehicleReport", "UploadReport", "UploadError", "payload_for", "upload_plan",
           "verify_downloads", "open_links", "upload_jobs", "check_plan_targets"]


PAYLOAD_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER: the component that owns the antenna array and its table
PAYLOAD_SUFFIX = "/payload"  # link name of a payload reached on its own link: "<uav link>/payload"


@dataclass(frozen=True)
class VehicleTarget:
    """Where one UAV is: ``name`` ("alice"/"jack"), the autopilot's connection string and ids, the seq-0
    convention, and its payload component (DESIGN "Topology of a real UAV"): ``payload_compid`` (191), reached
    on its own link ``payload_connection`` or, when that is None, on the autopilot's link (our emulator, or a
    companion computer's router).  ``autopilot``: the profile the HEARTBEAT named (:mod:`.autopilots`)."""

    name: str
    connection: str
    sysid: int
    compid: int = 1
    home_at_seq0: bool = False
    payload_connection: str | None = None
    payload_compid: int = PAYLOAD_COMPID
    autopilot: str = "generic"

    @property
    def label(self) -> str:
        return f"{self.name.capitalize()} (sysid {self.sysid})"

    @property
    def payload_label(self) -> str:
        return f"{self.name.capitalize()}'s payload (sysid {self.sysid}, component {self.payload_compid})"

    @property
    def profile(self):
        from .autopilots import profile_for

        return profile_for(self.autopilot)


@dataclass(frozen=True)
class Payload:
    mission: tuple
    table: BeamTable
    fence: tuple = ()  # fence items (mission_type FENCE) of the scenario's mavlink.geofence; () = leave the vehicle's
    fence_params: tuple = ()  # (name, value) of the fence's altitude limits (ArduPilot FENCE_* names)


def payload_for(plan, uav: str, home_at_seq0: bool) -> Payload:
    from .fence import fence_items, fence_params
    from .geodesy import Origin

    fence = plan.scenario.geofence
    return Payload(encode_mission(plan, uav, home_at_seq0=home_at_seq0), table_from_plan(plan, uav),
                   fence_items(fence, Origin.from_scenario(plan.scenario)), tuple(fence_params(fence).items()))


def paired_payloads(plan, targets) -> dict:
    """{uav: Payload} with each table bound to its mission and to one plan id shared by the pair.

    The plan id is the CRC32 of every vehicle's mission checksum and table CRC32 (in UAV order), so
    two vehicles hold the same id exactly when they hold the two halves of the same plan
    (docs/mavlink.md, "Consistent pairs").  Never 0 (0 means "no pair")."""
    from .transfer_kinds import MissionKind

    raw = {t.name: payload_for(plan, t.name, t.home_at_seq0) for t in targets}
    mission_crc = {u: MissionKind().checksum(p.mission) for u, p in raw.items()}
    blob = b"".join(struct.pack("<II", mission_crc[u], raw[u].table.crc32) for u in sorted(raw))
    plan_id = zlib.crc32(blob) & 0xFFFFFFFF or 1
    return {u: Payload(p.mission, p.table.paired(mission_crc[u], plan_id), p.fence, p.fence_params)
            for u, p in raw.items()}


def plan_id_of(payloads: dict) -> int:
    return next(iter(payloads.values())).table.plan_id


@dataclass
class VehicleReport:
    """What happened on one vehicle.  ``errors``: one line each; empty means uploaded and verified."""

    target: VehicleTarget
    mission_items: int
    table_entries: int
    table_crc32: int
    jobs: list = field(default_factory=list)  # JobResult per operation run
    mismatches: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    elapsed_s: float = 0.0
    downloaded_items: tuple | None = None  # the mission as read back (verify)
    downloaded_table: BeamTable | None = None  # the table as read back (verify)
    state: str = ""  # what the vehicle holds when that is not simply "this plan, verified"
    plan_id: int | None = None  # the plan id of the pair the vehicle holds, as read back
    downloaded_fence: tuple | None = None  # the fence items as read back (plans with mavlink.geofence)
    fence_items: int = 0

    @property
    def ok(self) -> bool:
        return not self.errors

    @property
    def attempts(self) -> int:
        return sum(j.attempts for j in self.jobs)


@dataclass
class UploadReport:
    vehicles: list
    forced: list = field(default_factory=list)  # planner.safety.SafetyProblem sent anyway (--force)
    homes: dict = field(default_factory=dict)  # uav -> home (e, n) in the plan's frame, as reported

    @property
    def ok(self) -> bool:
        return all(v.ok for v in self.vehicles)

    def vehicle(self, name: str) -> VehicleReport:
        return next(v for v in self.vehicles if v.target.name == name)

    def lines(self) -> list[str]:
        out = [f"warning: sent despite (--force): {p.line()}" for p in self.forced]
        for v in self.vehicles:
            status = "verified" if v.ok and not v.state else ("FAILED" if not v.ok else "not sent")
            fence = f", {v.fence_items} fence items" if v.fence_items else ""
            out.append(f"{v.target.label}: {v.mission_items} mission items, {v.table_entries} table entries "
                       f"(CRC32 {v.table_crc32:08x}){fence} -> {status} in {v.elapsed_s:.2f} s"
                       + (f", {v.attempts - len(v.jobs)} repeated operation(s)" if v.attempts > len(v.jobs) else ""))
            out += [f"  {e}" for e in v.errors]
            if v.state:
                out.append(f"  {v.target.label}: {v.state}")
        return out


class UploadError(A2GError):
    """Upload or verify failed on at least one vehicle; ``report`` says where and why."""

    def __init__(self, report: UploadReport):
        self.report = report
        super().__init__("; ".join(e for v in report.vehicles for e in v.errors))


def _unreachable(plan, targets, payloads, silent: dict, raise_on_error: bool) -> "UploadReport":
    reports = []
    for t in targets:
        p = payloads[t.name]
        rep = VehicleReport(t, len(p.mission), len(p.table.entries), p.table.crc32)
        if t.name in silent:
            rep.errors.append(f"{t.label}: {silent[t.name]}; nothing was sent to any vehicle")
        else:
            rep.state = "answered; nothing sent (another vehicle is unreachable), it keeps what it held"
        reports.append(rep)
    report = UploadReport(reports)
    if raise_on_error:
        raise UploadError(report)
    return report


def _state_after_failure(results, upload: bool, expected: int) -> str:
    """What a vehicle holds after its queue stopped (the table is staged before the mission commits the pair)."""
    ran = [j.outcome for j in results]
    done = {o.operation for o in ran if o.ok}
    if not upload:
        return "read-back failed or differs: it does not (verifiably) hold this plan"
    if not any(o.operation.startswith("beam table upload") for o in ran if o.ok):
        return "keeps its previous mission and table (nothing of this plan was stored)"
    if not any(o.operation.startswith("mission upload") for o in ran if o.ok):
        return ("keeps its previous mission and table: this plan's table is only staged and becomes current "
                "with this plan's mission, which did not arrive")
    return f"holds this plan's mission and table, but the read-back failed or differs ({len(done)} of {expected} steps ok)"


def verify_downloads(target: VehicleTarget, payload: Payload, mission_items, table_entries, table_crc: int,
                     plan_id: int | None = None) -> list[str]:
    """Differences between what was uploaded and what came back (empty = verified); the mission is compared
    with what the target's autopilot stores for it (:meth:`.autopilots.AutopilotProfile.compare_mission`)."""
    out = []
    diffs = target.profile.compare_mission(payload.mission, mission_items, skip_seq0=target.home_at_seq0)
    if diffs:
        out.append(f"{target.label}: mission verify: downloaded mission differs: " + "; ".join(diffs[:5])
                   + (f" (+{len(diffs) - 5} more)" if len(diffs) > 5 else ""))
    if table_crc != payload.table.crc32:
        out.append(f"{target.label}: beam table verify: CRC32 {table_crc:08x} != uploaded {payload.table.crc32:08x}")
    elif tuple(table_entries) != tuple(payload.table.entries):
        out.append(f"{target.label}: beam table verify: entries differ although the CRC32 matches")
    if plan_id is not None and plan_id != payload.table.plan_id:  # first: it says what the details below mean
        out.insert(0, f"{target.label}: pair verify: the vehicle's mission and table are plan {plan_id:08x}, not this "
                      f"plan {payload.table.plan_id:08x}" + (" (a mission without its table)" if plan_id == 0 else ""))
    return out


def plan_targets(plan, alice: str, jack: str | None, home_at_seq0: bool | None = None) -> list:
    """The VehicleTargets a plan needs (Jack only if the plan has him); ``--jack`` missing is a user error."""
    from planner.errors import A2GError

    sc = plan.scenario
    home0 = sc.home_at_seq0 if home_at_seq0 is None else home_at_seq0
    targets = [VehicleTarget("alice", alice, sc.alice_sysid, 1, home0)]
    if plan.jack_m is not None:
        if not jack:
            raise A2GError(f"plan {plan.scheme!r} has Jack; give --jack CONN")
        targets.append(VehicleTarget("jack", jack, sc.jack_sysid, 1, home0))
    return targets


def check_plan_targets(plan, targets) -> None:
    """Every UAV of the plan has a target (raises :class:`A2GError` naming the missing ones)."""
    names = uav_names(plan)
    missing = [n for n in names if n not in {t.name for t in targets}]
    if missing:
        raise A2GError(f"plan {plan.scheme!r} has {', '.join(names)}; no connection given for {', '.join(missing)}")


def open_links(targets, *, signing=None, name=lambda t: t.label) -> list[VehicleLink]:
    """One :class:`VehicleLink` per target, and one more per payload on its own link (named
    ``name(t) + PAYLOAD_SUFFIX``); signing link ids 0, 1, ...; closes what it opened on failure."""
    links = []
    try:
        for t in targets:
            links.append(VehicleLink(name(t), t.connection, t.sysid, t.compid,
                                     signing=None if signing is None else signing.with_link_id(len(links))))
            if t.payload_connection:
                links.append(VehicleLink(name(t) + PAYLOAD_SUFFIX, t.payload_connection, t.sysid, t.payload_compid,
                                         signing=None if signing is None else signing.with_link_id(len(links))))
    except BaseException:
        for link in links:  # do not leak the sockets already opened
            link.close()
        raise
    return links


@dataclass(frozen=True)
class VehicleJobs:
    """One vehicle's operation factories: the autopilot's (fence parameters and items, mission; their
    downloads) and the payload component's (the beam table; its download)."""

    autopilot_upload: tuple
    autopilot_verify: tuple
    payload_upload: tuple
    payload_verify: tuple

    def queues(self, link: str, payload_link: str) -> dict:
        """{link name: factories}.  A payload on the autopilot's own link (our emulator) gets its table before
        the mission, which makes the staged table current (docs/mavlink.md, "Consistent pairs")."""
        if payload_link == link:
            return {link: list(self.payload_upload + self.autopilot_upload + self.autopilot_verify
                               + self.payload_verify)}
        return {link: list(self.autopilot_upload + self.autopilot_verify),
                payload_link: list(self.payload_upload + self.payload_verify)}


def upload_jobs(payload: Payload, target: VehicleTarget, *, timeouts: Timeouts = Timeouts(), upload: bool = True,
                verify: bool = True) -> VehicleJobs:
    """The operation factories of one vehicle (:class:`VehicleJobs`): only common-dialect messages go to
    the autopilot; the beam table goes to the payload component."""
    from .command import ParamSetOp
    from .items import MAV_MISSION_TYPE_FENCE

    tgt = (target.sysid, target.compid)
    ptgt = (target.sysid, target.payload_compid)
    au, av, pu, pv = [], [], [], []
    if upload:
        au += [lambda name=name, value=value: ParamSetOp(name, value, tgt, timeouts=timeouts)
               for name, value in payload.fence_params]
        if payload.fence:
            au.append(lambda: upload_op(payload.fence, tgt, mission_type=MAV_MISSION_TYPE_FENCE, timeouts=timeouts))
        au.append(lambda: upload_op(payload.mission, tgt, timeouts=timeouts))
        pu.append(lambda: table_upload_op(payload.table, ptgt, timeouts=timeouts))
    if verify:
        if payload.fence:
            av.append(lambda: download_op(tgt, mission_type=MAV_MISSION_TYPE_FENCE, timeouts=timeouts))
        av.append(lambda: download_op(tgt, timeouts=timeouts))
        pv.append(lambda: table_download_op(ptgt, timeouts=timeouts))
    return VehicleJobs(tuple(au), tuple(av), tuple(pu), tuple(pv))


def _vehicle_report(t: VehicleTarget, p: Payload, jobs: VehicleJobs, results: dict, link: str, payload_link: str,
                    upload: bool, verify: bool) -> VehicleReport:
    """What one vehicle's queues did: errors of the first failed operation, else the read-back comparison."""
    res: list[JobResult] = list(results.get(link, []))
    if payload_link != link:
        res += results.get(payload_link, [])
    rep = VehicleReport(t, len(p.mission), len(p.table.entries), p.table.crc32, res, fence_items=len(p.fence),
                        elapsed_s=sum(j.elapsed_s for j in res))
    expected = len(jobs.autopilot_upload + jobs.autopilot_verify + jobs.payload_upload + jobs.payload_verify)
    failed = [j.outcome for j in res if not j.outcome.ok]
    by_op = {j.outcome.operation: j.outcome for j in res}
    if failed:
        o = failed[0]
        who = t.payload_label if o.operation.startswith("beam table") else t.label
        rep.errors.append(str(BeamTableError(who, o) if o.operation.startswith("beam table") else MissionError(who, o)))
    elif len(res) < expected:  # a queue only stops on failure -- or at the overall deadline
        rep.errors.append(f"{t.label}: only {len(res)} of {expected} operations ran")
    elif verify:
        dl_mission, dl_table = by_op["mission download"], by_op["beam table download"]
        rep.downloaded_items = tuple(dl_mission.items)
        meta = dl_table.meta
        rep.downloaded_table = BeamTable(tuple(dl_table.items), p.table.n_slots, p.table.slot_s,
                                         int(meta.get("mission_crc32", 0)), int(meta.get("plan_id", 0)))
        rep.plan_id = rep.downloaded_table.plan_id
        rep.mismatches = verify_downloads(t, p, dl_mission.items, dl_table.items, dl_table.checksum, rep.plan_id)
        if p.fence:
            dl_fence = by_op["fence download"]
            rep.downloaded_fence = tuple(dl_fence.items)
            diffs = compare_items(p.fence, dl_fence.items)
            if diffs:
                rep.mismatches.append(f"{t.label}: fence verify: downloaded fence differs: " + "; ".join(diffs[:5]))
        rep.errors += rep.mismatches
    if rep.errors:
        rep.state = _state_after_failure(res, upload, expected)
    return rep


def _with_profiles(gs, names: dict, targets, on_message, wait_s: float = 5.0) -> list:
    """The targets with the autopilot each HEARTBEAT names (``autopilot`` field: 3 ArduPilot, 12 PX4) and that
    autopilot's seq-0 rule; a target that sends no heartbeat within ``wait_s`` keeps what it had."""
    from .autopilots import profile_for

    seen: dict = {}
    ids = {names[t.name]: (t.sysid, t.compid) for t in targets}

    def note(link, msg):
        if msg.get_type() == "HEARTBEAT" and (msg.get_srcSystem(), msg.get_srcComponent()) == ids.get(link):
            seen.setdefault(link, int(msg.autopilot))
        if on_message is not None:
            on_message(link, msg)
    gs.pump(wait_s, note, until=lambda: len(seen) == len(ids))
    out = []
    for t in targets:
        a = seen.get(names[t.name])
        if a is None:
            out.append(t)
            continue
        prof = profile_for(a)
        out.append(replace(t, autopilot=prof.name, home_at_seq0=prof.home_at_seq0_for(t.home_at_seq0)))
    return out


def upload_plan(plan, targets, *, signing=None, timeouts: Timeouts = Timeouts(), verify: bool = True,
                progress=None, on_result=None, attempts: int = 3, tlog=None,
                raise_on_error: bool = True, gs: GroundStation | None = None, upload: bool = True,
                on_message=None, deadline_s: float | None = None, force: bool = False,
                detect_autopilot: bool = True) -> UploadReport:
    """Upload ``plan`` to every target concurrently (and verify).  Raises :class:`UploadError`.

    ``targets``: :class:`VehicleTarget` per UAV of the plan.  ``signing``: a
    :class:`~mavlink_bridge.signing.Signing` used on every link (link ids 0, 1, ...).
    ``progress(label, Progress)``: per item; ``on_result(label, JobResult)`` per operation;
    ``attempts``: see :class:`~mavlink_bridge.link.GroundStation`; ``tlog``: path of a .tlog.
    ``gs``: run on this ground station instead of opening links (its links are named by
    the UAV name or the target label; ``signing``/``tlog`` are then the station's);
    ``upload=False``: only download and compare; ``on_message``: every message received.

    The pre-flight gate (:mod:`mavlink_bridge.preflight`) runs first: the plan's own checks before
    any link opens, then the home each vehicle reports; a refusal raises
    :class:`planner.safety.SafetyRefusal` with nothing of the plan sent.  ``force`` sends a plan
    with problems anyway (never one below the separation floor); they are in ``report.forced``.
    """
    from planner.safety import check_plan_safe

    from .geodesy import Origin
    from .preflight import read_homes

    targets = list(targets)
    check_plan_targets(plan, targets)
    if not upload and not verify:
        raise A2GError("upload_plan: nothing to do (upload and verify both off)")
    check_plan_safe(plan, force=force)  # before any link is opened
    payloads = paired_payloads(plan, targets)
    own = gs is None
    if own:
        if tlog is not None and isinstance(tlog, (str, os.PathLike)):
            parent = os.path.dirname(os.path.abspath(tlog))
            if not os.path.isdir(parent) or not os.access(parent, os.W_OK) or os.path.isdir(tlog):
                raise A2GError(f"--tlog: got {str(tlog)!r}; allowed: a file path in an existing, writable directory")
        links = open_links(targets, signing=signing)
        gs = GroundStation(links, tlog=tlog)
        names = {t.name: t.label for t in targets}
    else:
        names = {t.name: (t.name if t.name in gs.links else t.label) for t in targets}
    pnames = {t.name: names[t.name] + PAYLOAD_SUFFIX if t.payload_connection else names[t.name] for t in targets}
    unknown = [n for n in (*names.values(), *pnames.values()) if n not in gs.links]
    if unknown:
        raise A2GError(f"upload_plan: the ground station has no link named {', '.join(unknown)}")
    jobs = {t.name: upload_jobs(payloads[t.name], t, timeouts=timeouts, upload=upload, verify=verify) for t in targets}
    queues = {}
    for t in targets:
        queues.update(jobs[t.name].queues(names[t.name], pnames[t.name]))
    try:
        if detect_autopilot:  # the profile of each autopilot (its mission storage, seq-0 rule) from its HEARTBEAT
            targets = _with_profiles(gs, names, targets, on_message, wait_s=min(3.0, 2.0 * timeouts.default_s))
            payloads = paired_payloads(plan, targets)
            jobs = {t.name: upload_jobs(payloads[t.name], t, timeouts=timeouts, upload=upload, verify=verify)
                    for t in targets}
            queues = {}
            for t in targets:
                queues.update(jobs[t.name].queues(names[t.name], pnames[t.name]))
        patience = 180.0 if any(t.profile.boots_on_ground for t in targets) else 0.0  # ArduCopter: home after its GPS fix
        homes, no_home, silent = read_homes(gs, names, targets, Origin.from_scenario(plan.scenario),
                                            timeouts=timeouts, on_message=on_message, patience_s=patience)
        if silent:  # nothing goes to any vehicle while one of them cannot be reached: never half a pair
            return _unreachable(plan, targets, payloads, silent, raise_on_error)
        forced = check_plan_safe(plan, force=force, homes=homes, extra=no_home)
        results = gs.run(queues, progress=progress, on_result=on_result, attempts=attempts, on_message=on_message,
                         deadline_s=deadline_s)
    finally:
        if own:
            gs.close()
    reports = [_vehicle_report(t, payloads[t.name], jobs[t.name], results, names[t.name], pnames[t.name], upload, verify)
               for t in targets]
    if any(r.errors for r in reports):
        for r in reports:
            if not r.errors:
                r.state = (f"holds this plan (id {plan_id_of(payloads):08x}), verified -- but not every vehicle does: "
                           "do not fly this pair (run and fly refuse)")
    report = UploadReport(reports, forced=forced, homes=homes)
    if raise_on_error and not report.ok:
        raise UploadError(report)
    return report
