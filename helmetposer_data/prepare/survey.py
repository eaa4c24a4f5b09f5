"""Prepare's first pass: every bag of a root surveyed once, the survey kept in the slot.

A prepared file of a dataset root depends on its bag, the settings and what prepare derives
from the *set* of recordings of the root (the helmet calibration, the device intrinsics:
:mod:`~helmetposer_data.prepare.helmet`). So that this set does not depend on which
sequences were asked for, every raw bag of the root is surveyed before anything is built:
its IMUs' own calibration, clock prior and (``intrinsics="estimate"``) intrinsics
(``groundtruth.survey_recording``). A survey is cheap next to a conversion (no labels) and is
done once per bag and settings: it is written to
``ROOT/prepared/<fingerprint>/survey/A_w.survey.json`` (:meth:`DatasetRoot.survey`) with the
bag's size, mtime and sha256, and reused while the bag and the package version are the same.
A bag being prepared whose file depends on no other recording (:func:`own_plan`) is built in
the same pass from the same read (:func:`survey_bag`): one read and one calibration per bag.

The recordings of the root are those with a raw bag plus those surveyed earlier whose bag
has since been removed (their survey stays in the slot): deleting raw bags after preparing
(to save disk) changes no label. To leave a recording out of the helmet calibration, delete
its bag *and* its survey file (or the slot).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from helmetposer_data import atomic
from helmetposer_data._version import __version__
from helmetposer_data.cache import (
    DEFAULT_IMU_TOPICS,
    DEFAULT_VICON_TOPIC,
    DerivedInputs,
    bag_sha256,
    resolve_acc_units,
)
from helmetposer_data.cache.key import topics_json
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth.records import Calibration
from helmetposer_data.layout import DatasetRoot

if TYPE_CHECKING:  # annotations only: the intrinsics package is light, the pipeline is not
    from helmetposer_data.bag import RecordedSequence
    from helmetposer_data.groundtruth import SurveyedRecording
    from helmetposer_data.groundtruth.intrinsics import RecordingIntrinsics
    from helmetposer_data.prepare.helmet import OwnEstimate
    from helmetposer_data.prepare.jobs import Job, PrepareResult

__all__ = [
    "SURVEY_VERSION",
    "BagSurvey",
    "ImuSurvey",
    "load_survey",
    "own_plan",
    "survey_bag",
    "survey_root",
    "surveys_of",
]

#: Version of the survey file's content; bump when what it holds or means changes.
SURVEY_VERSION = 1


@dataclass(frozen=True)
class ImuSurvey:
    """One IMU of one surveyed bag.

    Attributes:
        calibration: Its own calibration (None: calibration failed or impossible).
        clock_prior_s: The record-stamp prior of the clock offset [s] (NaN: unknown).
        intrinsics: Its own intrinsics (``RecordingIntrinsics.to_dict()``), or None.
        error: Why there is no calibration ("" when there is one).
        rescuable: The error is a calibration failure that the helmet's calibration can
            replace (False: the streams give no ground truth at all; the conversion says why).
    """

    calibration: Calibration | None
    clock_prior_s: float = math.nan
    intrinsics: dict[str, object] | None = None
    error: str = ""
    rescuable: bool = True

    def own_intrinsics(self, label: str) -> RecordingIntrinsics | None:
        """The intrinsics as the pipeline's record, labelled ``label`` (None: none)."""
        from helmetposer_data.prepare.helmet import intrinsics_from

        return intrinsics_from(self.intrinsics, label)


@dataclass(frozen=True)
class BagSurvey:
    """One surveyed bag.

    Attributes:
        sequence_id: The recording.
        sha256: Its bag's sha256.
        imus: IMU name -> :class:`ImuSurvey`.
        error: Why the bag could not be read at all ("" when it could).
    """

    sequence_id: str
    sha256: str
    imus: dict[str, ImuSurvey] = field(default_factory=dict)
    error: str = ""

    @property
    def tag(self) -> str:
        """``A_w@<sha256 prefix>``: the recording and its bag's version, for provenance."""
        return f"{self.sequence_id}@{self.sha256[:12]}"

    def own_inputs(self, imu: str) -> DerivedInputs:
        """The inputs of ``imu`` from this recording alone: its own calibration and intrinsics.

        Raises:
            KeyError: The IMU was not surveyed.
        """
        found = self.imus[imu]
        return DerivedInputs(
            calibration=found.calibration,
            calibration_source="estimated",
            intrinsics=found.own_intrinsics(f"{self.sequence_id}/{imu}"),
            recordings=(self.tag,),
        )

    def own(self, imu: str) -> OwnEstimate | None:
        """The IMU's own estimate (None: no calibration)."""
        from helmetposer_data.prepare.helmet import OwnEstimate

        found = self.imus.get(imu)
        if found is None or found.calibration is None:
            return None
        label = f"{self.sequence_id}/{imu}"
        return OwnEstimate(
            self.sequence_id, found.calibration, found.clock_prior_s, found.own_intrinsics(label)
        )


def _key(settings: GroundTruthConfig) -> dict[str, object]:
    return {
        "survey_version": SURVEY_VERSION,
        "package_version": __version__,
        "config_fingerprint": settings.fingerprint(),
        "topics_json": topics_json(DEFAULT_IMU_TOPICS, DEFAULT_VICON_TOPIC),
    }


def _to_json(survey: BagSurvey, bag: Path, settings: GroundTruthConfig) -> dict[str, object]:
    stat = bag.stat()
    imus = {
        name: {
            "calibration": None if s.calibration is None else s.calibration.to_dict(),
            "clock_prior_s": s.clock_prior_s,
            "intrinsics": s.intrinsics,
            "error": s.error,
            "rescuable": s.rescuable,
        }
        for name, s in survey.imus.items()
    }
    return {
        **_key(settings),
        "sequence_id": survey.sequence_id,
        "bag": {"size": stat.st_size, "mtime_ns": stat.st_mtime_ns, "sha256": survey.sha256},
        "imus": imus,
        "error": survey.error,
    }


def _imu_from_json(data: Mapping[str, object]) -> ImuSurvey:
    cal = data.get("calibration")
    intrinsics = data.get("intrinsics")
    prior = data.get("clock_prior_s")
    return ImuSurvey(
        calibration=Calibration.from_dict(cal) if isinstance(cal, Mapping) else None,
        clock_prior_s=float(prior) if isinstance(prior, (int, float)) else math.nan,
        intrinsics=dict(intrinsics) if isinstance(intrinsics, Mapping) else None,
        error=str(data.get("error", "")),
        rescuable=bool(data.get("rescuable", True)),
    )


def load_survey(
    path: Path, settings: GroundTruthConfig, bag: Path | None = None
) -> BagSurvey | None:
    """The survey stored at ``path`` when it is current (None: missing, stale or unreadable).

    Current means: this package and survey version, these settings and topics and, when the
    bag is given and present, the same bag (size and mtime, else its sha256).
    """
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if any(data.get(k) != v for k, v in _key(settings).items()):
            return None
        recorded = data["bag"]
        sha = str(recorded["sha256"])
        if bag is not None and bag.exists():
            stat = bag.stat()
            same = (stat.st_size, stat.st_mtime_ns) == (recorded["size"], recorded["mtime_ns"])
            if not same and bag_sha256(bag) != sha:
                return None
        imus = {str(k): _imu_from_json(v) for k, v in dict(data["imus"]).items()}
        return BagSurvey(str(data["sequence_id"]), sha, imus, str(data.get("error", "")))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _survey_imus(
    recorded: RecordedSequence, settings: GroundTruthConfig
) -> tuple[dict[str, ImuSurvey], dict[str, SurveyedRecording]]:
    """Each IMU's survey, and the surveyed recordings that can go on to the labels."""
    from helmetposer_data.groundtruth import GroundTruthError, SurveyedRecording, vicon_front

    out, surveyed = {}, {}
    shared = vicon_front(recorded.vicon, settings)  # the Vicon's work once per recording
    for name, imu in recorded.imus.items():
        try:
            surveyed[name] = SurveyedRecording(imu, recorded.vicon, settings, vicon_front=shared)
        except (GroundTruthError, ValueError) as exc:
            out[name] = ImuSurvey(None, error=str(exc), rescuable=False)
            continue
        found = surveyed[name].survey
        own = None if found.intrinsics is None else found.intrinsics.to_dict()
        out[name] = ImuSurvey(
            found.calibration, found.clock_prior_s, own, found.error, rescuable=True
        )
    return out, surveyed


def _read(bag: Path) -> RecordedSequence:
    from helmetposer_data.bag import read_sequence

    return read_sequence(
        bag,
        DEFAULT_IMU_TOPICS,
        DEFAULT_VICON_TOPIC,
        acc_units=resolve_acc_units(DEFAULT_IMU_TOPICS),  # type: ignore[arg-type]
    )


def own_plan(
    survey: BagSurvey, imus: Sequence[str], settings: GroundTruthConfig
) -> dict[str, DerivedInputs] | None:
    """Each IMU's inputs when the file can depend on no other recording (None: it may).

    That is: the bag was read, every IMU has its own calibration that is not weak
    (``helmet.weakness``, a function of the calibration alone) and the labels are the
    paper's (corrected labels take the device's intrinsics over the recordings). Then the
    plan over any set of recordings gives exactly these inputs
    (:meth:`BagSurvey.own_inputs`; ``prepare.run``), so the file can be built in the same
    pass as the survey.
    """
    from helmetposer_data.prepare.helmet import weakness

    if survey.error or settings.corrected_labels:
        return None
    out = {}
    for imu in imus:
        found = survey.imus.get(imu)
        if found is None or found.calibration is None or weakness(found.calibration):
            return None
        out[imu] = survey.own_inputs(imu)
    return out


def _store(
    root: DatasetRoot, survey: BagSurvey, bag: Path, settings: GroundTruthConfig
) -> BagSurvey:
    """Write the survey to the slot (atomic) and read it back: what later runs will use."""
    path = root.survey(survey.sequence_id, settings)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, json.dumps(_to_json(survey, bag, settings), sort_keys=True) + "\n")
    return load_survey(path, settings) or survey


def _single_pass(job: Job | None) -> bool:
    """The job reads the bag as the survey does (the default topics and units)."""
    return (
        job is not None
        and job.imu_topics is None
        and job.vicon_topic == DEFAULT_VICON_TOPIC
        and job.acc_units is None
    )


def survey_bag(
    root: DatasetRoot,
    sequence_id: str,
    settings: GroundTruthConfig,
    build: Job | None = None,
) -> tuple[BagSurvey, PrepareResult | None]:
    """Survey the raw bag of ``sequence_id``, store the survey in the slot (atomic).

    The stored survey is read back, so what every later run uses is exactly what is on disk.
    With ``build`` (a job on the default topics) whose file can depend on no other recording
    (:func:`own_plan`), the file is built in the same pass, from the same read and re-timed
    streams, with the inputs read back from the stored survey: the file any later plan asks
    for (the same key), so it is built once.

    Returns:
        The survey, and the build's result (None: not built here).
    """
    bag = root.raw(sequence_id)
    sha = bag_sha256(bag)
    recorded: RecordedSequence | None = None
    surveyed: dict[str, SurveyedRecording] = {}
    try:
        recorded = _read(bag)
        imus, surveyed = _survey_imus(recorded, settings)
        survey = BagSurvey(sequence_id, sha, imus)
    except (ValueError, RuntimeError, OSError) as exc:  # the bag cannot be read at all
        survey = BagSurvey(sequence_id, sha, {}, str(exc))
    survey = _store(root, survey, bag, settings)
    if build is None or recorded is None or not _single_pass(build):
        return survey, None
    derived = own_plan(survey, list(build.topics), settings)
    if derived is None:
        return survey, None
    from helmetposer_data.cache.build import ReadBag
    from helmetposer_data.prepare.jobs import rebuild_note, run_job, stale_reason_of

    job = replace(build, derived=derived)
    why = rebuild_note(job, stale_reason_of(job))
    result = run_job(job, ReadBag(recorded, surveyed))
    return survey, replace(result, notes=(why, *result.notes)) if why else result


def _survey_task(
    task: tuple[DatasetRoot, str, GroundTruthConfig, Job | None],
) -> tuple[BagSurvey, PrepareResult | None]:
    return survey_bag(*task)


def _survey_cost(task: tuple[DatasetRoot, str, GroundTruthConfig, Job | None]) -> float:
    """The bag's size: the survey (and build) of a bag takes time in proportion to it."""
    from helmetposer_data.prepare.jobs import bag_size

    return bag_size(task[0].raw(task[1]))


def survey_root(
    root: DatasetRoot,
    settings: GroundTruthConfig,
    *,
    build: Mapping[str, Job] | None = None,
    workers: int = 1,
    progress: bool = False,
) -> tuple[dict[str, BagSurvey], dict[str, PrepareResult]]:
    """The survey of every recording of the root, and the files built in the same pass.

    Bags without a current survey are surveyed (in ``workers`` processes) and stored; those
    with a job in ``build`` (sequence id -> job) whose file depends on no other recording
    are built in the same read (:func:`survey_bag`).

    Returns:
        Sequence id -> survey (raw bags, then earlier surveys whose bag is gone; registry
        order), and sequence id -> result of the files built here.
    """
    from helmetposer_data.prepare.jobs import run_parallel

    out: dict[str, BagSurvey] = {}
    missing: list[str] = []
    for seq in root.raw_sequences():
        found = load_survey(root.survey(seq, settings), settings, root.raw(seq))
        if found is None:
            missing.append(seq)
        else:
            out[seq] = found
    build = build or {}
    tasks = [(root, seq, settings, build.get(seq)) for seq in missing]
    desc = "prepare" if any(task[3] is not None for task in tasks) else "survey"
    done = run_parallel(_survey_task, tasks, workers, progress, desc, cost=_survey_cost)
    built: dict[str, PrepareResult] = {}
    for seq, (survey, result) in zip(missing, done, strict=True):
        out[seq] = survey
        if result is not None:
            built[seq] = result
    for seq in root.surveyed(settings):  # recordings whose bag is gone: their survey stays
        if seq not in out and (found := load_survey(root.survey(seq, settings), settings)):
            out[seq] = found
    return {seq: out[seq] for seq in sorted(out, key=_registry_order)}, built


def surveys_of(
    root: DatasetRoot,
    settings: GroundTruthConfig,
    *,
    workers: int = 1,
    progress: bool = False,
) -> dict[str, BagSurvey]:
    """The survey of every recording of the root (raw bags, then earlier surveys), in order.

    Bags without a current survey are surveyed (in ``workers`` processes) and stored.
    """
    return survey_root(root, settings, workers=workers, progress=progress)[0]


def _registry_order(seq: str) -> tuple[int, str]:
    from helmetposer_data import registry

    ids: Sequence[str] = list(registry.SEQUENCES)
    return (ids.index(seq), seq) if seq in ids else (len(ids), seq)
