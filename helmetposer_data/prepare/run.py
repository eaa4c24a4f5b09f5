"""Preparing sequences: the one orchestrator (parallel workers, progress, results, download).

Every prepared file of a dataset root lives in the slot of the ground-truth settings that
built it, ``ROOT/prepared/<fingerprint>/A_w.h5`` (:mod:`helmetposer_data.layout`): preparing
with settings S reads and (re)builds only S's slot and never touches files built otherwise.
Inside a slot, a file that is stale for another reason (bag changed, package or schema
version) is rebuilt.

- :func:`prepare_root`: prepare (all or some) raw bags of a root, in parallel processes;
- :func:`ensure_prepared`: what :class:`~helmetposer_data.dataset.HelmetPoserDataset` calls:
  the paths of up-to-date files, preparing (and with ``download=True`` fetching) what is
  missing or stale;
- :func:`prepare_bag`: one bag to one file (your own recording).

Reproducible: a prepared file depends only on its bag, the settings and what is derived from
the *set* of recordings of the root, never on the order or subset of preparation:

1. survey (:mod:`~helmetposer_data.prepare.survey`, parallel, once per bag and settings,
   kept in the slot): every raw bag of the root, asked for or not, gets its IMUs' own
   calibration and (``intrinsics="estimate"``) intrinsics. A bag asked for whose file can
   depend on no other recording (every IMU calibrated, none weak, paper labels:
   ``survey.own_plan``) is built in the same pass, from the same read and re-timed streams,
   with the inputs read back from its stored survey: the file step 3 would build;
2. plan (:mod:`~helmetposer_data.prepare.helmet`): from all surveys, the helmet's
   calibration and the devices' intrinsics; each sequence's inputs follow: its own
   calibration, or the helmet's where its own failed or is weak (the sequence is kept and
   its summary says so), and with ``corrected_labels=True`` the device's intrinsics;
3. build (parallel) what step 1 did not: a file is stale when its key differs, which
   includes the digest of those inputs (``derived_digest``: the calibration and intrinsics
   used and which recordings' bags they come from; empty for a file of its own bag alone).
   Adding a recording of the helmet to ``raw/`` thus
   rebuilds the files that used the helmet's calibration, and the result says why
   (``rebuilt: ... (livox: inputs from recordings +E_w@...)``); :func:`ensure_prepared`
   (the dataset) rebuilds such a file, or refuses it when its bag is gone.

Example:
    >>> from helmetposer_data.config import GroundTruthConfig
    >>> results = prepare_root("~/data/hp", "A_w,B_r", workers=2)  # doctest: +SKIP
    >>> long = GroundTruthConfig(window_intervals=200)
    >>> ensure_prepared("~/data/hp", ["A_w"], long)  # doctest: +SKIP
    {'A_w': PosixPath('/home/me/data/hp/prepared/3f0c.../A_w.h5')}
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from helmetposer_data import registry
from helmetposer_data.cache import (
    DEFAULT_VICON_TOPIC,
    DerivedInputs,
    GravityWarning,
    ImuSummary,
    gravity_note,
)
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.layout import BAG_SUFFIX, DatasetRoot
from helmetposer_data.prepare.jobs import (
    Job,
    PrepareError,
    PrepareResult,
    RootLike,
    as_root,
    rebuild_note,
    run_job,
    run_jobs,
    stale_reason_of,
)
from helmetposer_data.prepare.survey import BagSurvey, survey_root

if TYPE_CHECKING:  # the dataset-wide pass imports the pipeline (scipy) only when it runs
    from helmetposer_data.prepare.helmet import ImuHelmet

__all__ = [
    "PrepareError",
    "PrepareResult",
    "RootLike",
    "ensure_prepared",
    "helmets_of",
    "helmets_over",
    "prepare_bag",
    "prepare_root",
]

logger = logging.getLogger(__name__)


def prepare_bag(
    bag_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    *,
    sequence_id: str | None = None,
    imu_topics: Mapping[str, str] | None = None,
    vicon_topic: str = DEFAULT_VICON_TOPIC,
    settings: GroundTruthConfig | None = None,
    acc_units: Mapping[str, str] | None = None,
    force: bool = False,
    gravity_named: bool = False,
) -> PrepareResult:
    """Convert one bag (:func:`helmetposer_data.cache.convert_bag`) and summarise it.

    Errors are caught and returned in :attr:`PrepareResult.error`. A bag that is not a
    HelmetPoser recording and gets the HelmetPoser lab's gravity (the default) has a note
    saying so and how to set it (``cache.gravity_note``), unless ``gravity_named`` (the user
    gave that value on purpose, e.g. ``--gravity``).
    """
    bag = Path(bag_path).expanduser()
    job = Job(
        bag,
        Path(out_path).expanduser(),
        sequence_id,
        settings,
        force,
        imu_topics,
        vicon_topic,
        acc_units,
    )
    with warnings.catch_warnings():  # said once, in the result's notes
        warnings.simplefilter("ignore", GravityWarning)
        result = run_job(job)
    note = gravity_note(result.sequence_id, job.topics, settings or GroundTruthConfig())
    if note and not gravity_named:
        result = replace(result, notes=(*result.notes, note))
    return result


def _download(root: DatasetRoot, ids: list[str]) -> None:
    from helmetposer_data import download as downloader

    try:
        downloader.download(root.path, ids).raise_for_failures()
    except (downloader.DownloadError, registry.RegistryError) as exc:
        raise PrepareError(f"download of {','.join(ids)} into {root.path} failed: {exc}") from exc


def _no_raw_error(root: DatasetRoot, missing: list[str] | None) -> PrepareError:
    if missing is None:
        hint = ""
        if any(root.path.glob(f"*{BAG_SUFFIX}")):
            hint = (
                f"; {root.path} holds bags itself: give the folder above raw/, {root.path.parent}"
            )
        return PrepareError(
            f"no raw bag under {root.raw_dir}; get them with `python -m "
            f"helmetposer_data.download --root {root.path}` (or --from-dir DIR){hint}"
        )
    names = ",".join(missing)
    return PrepareError(
        f"no raw bag for {names} under {root.raw_dir}; get them with `python -m "
        f"helmetposer_data.download --root {root.path} --sequences {names}` (or --from-dir DIR)"
    )


def _select(root: DatasetRoot, sequences: Iterable[str] | str | None, download: bool) -> list[str]:
    if sequences is None:
        found = root.raw_sequences()
        if not found and download:
            _download(root, list(registry.SEQUENCES))
            found = root.raw_sequences()
        if not found:
            raise _no_raw_error(root, None)
        return found
    wanted = [s.id for s in registry.select_sequences(sequences=sequences)]
    missing = [s for s in wanted if not root.raw(s).is_file()]
    if missing and download:
        _download(root, missing)
        missing = [s for s in missing if not root.raw(s).is_file()]
    if missing:
        raise _no_raw_error(root, missing)
    return wanted


def _root_jobs(
    root: DatasetRoot, ids: Iterable[str], settings: GroundTruthConfig, force: bool
) -> list[Job]:
    root.ensure_slot(settings)
    return [Job(root.raw(s), root.prepared(s, settings), s, settings, force) for s in ids]


def helmets_of(
    summaries: Mapping[str, Mapping[str, ImuSummary]],
    settings: GroundTruthConfig,
    imus: Iterable[str] = (),
) -> dict[str, ImuHelmet]:
    """IMU name -> the helmet's calibration and device intrinsics over prepared files.

    Every IMU of the summaries is included, and those of ``imus`` (empty when unseen). Used
    to report over a batch (:func:`~helmetposer_data.prepare.summary.summarize`); what a
    file is built with comes from the root's surveys (:func:`helmets_over`).
    """
    from helmetposer_data.prepare.helmet import helmet_of

    imus = sorted({imu for per_imu in summaries.values() for imu in per_imu} | set(imus))
    with_intrinsics = settings.intrinsics == "estimate"
    return {imu: helmet_of(imu, summaries, with_intrinsics=with_intrinsics) for imu in imus}


def helmets_over(
    surveys: Mapping[str, BagSurvey], settings: GroundTruthConfig, imus: Iterable[str] = ()
) -> dict[str, ImuHelmet]:
    """IMU name -> the helmet's calibration and device intrinsics over the root's surveys.

    Depends only on the set of recordings surveyed (every raw bag of the root), never on
    which sequences a run asked for.
    """
    from helmetposer_data.prepare.helmet import helmet_of

    imus = sorted({imu for s in surveys.values() for imu in s.imus} | set(imus))
    with_intrinsics = settings.intrinsics == "estimate"
    return {
        imu: helmet_of(
            imu,
            [own for s in surveys.values() if (own := s.own(imu)) is not None],
            with_intrinsics=with_intrinsics,
        )
        for imu in imus
    }


@dataclass(frozen=True)
class _Plan:
    """What one sequence of a root is built with (from the surveys), or why it cannot be."""

    derived: dict[str, DerivedInputs] | None
    notes: tuple[str, ...] = ()
    error: str | None = None
    calibration_failures: dict[str, str] = field(default_factory=dict)


def _tags(surveys: Mapping[str, BagSurvey], sequence_ids: Iterable[str]) -> tuple[str, ...]:
    """``A_w@<sha>`` of each recording (``A_w`` or ``A_w/livox``) that the root surveyed."""
    out = []
    for name in sequence_ids:
        seq = name.split("/", 1)[0]
        out.append(surveys[seq].tag if seq in surveys else seq)
    return tuple(sorted(set(out)))


def _with_device(
    inputs: DerivedInputs,
    helmet: ImuHelmet,
    settings: GroundTruthConfig,
    surveys: Mapping[str, BagSurvey],
) -> DerivedInputs:
    device = helmet.device
    if not settings.corrected_labels or device is None or len(device.recordings) < 2:
        return inputs
    note = (
        f"corrected labels with the {helmet.imu} intrinsics of {len(device.recordings)} recordings"
    )
    return replace(
        inputs,
        device=device,
        notes=(*inputs.notes, note),
        recordings=tuple(sorted({*inputs.recordings, *_tags(surveys, device.recordings)})),
    )


def _imu_plan(
    survey: BagSurvey,
    imu: str,
    helmet: ImuHelmet,
    settings: GroundTruthConfig,
    surveys: Mapping[str, BagSurvey],
) -> tuple[DerivedInputs | None, str]:
    """The inputs of one IMU (None: estimate it in the conversion) and a failure, if any."""
    found = survey.imus.get(imu)
    if found is None or (found.calibration is None and not found.rescuable):
        return None, ""  # the conversion raises the streams' own error
    seq = survey.sequence_id
    if found.calibration is None:
        rescue = helmet.fallback(None, found.error)
        if rescue is None:
            return None, found.error
        rescue = replace(rescue, recordings=_tags(surveys, helmet.recordings))
        return _with_device(rescue, helmet, settings, surveys), ""
    inputs = survey.own_inputs(imu)
    if seq in helmet.weak:
        rescue = helmet.fallback(found.calibration, helmet.weak[seq])
        if rescue is None:
            note = (
                f"calibration weak ({helmet.weak[seq]}); kept it (no helmet calibration: fewer "
                "than 2 recordings of the root calibrate it well)"
            )
            inputs = replace(inputs, notes=(note,))
        else:
            tags = (survey.tag, *_tags(surveys, helmet.recordings))
            inputs = replace(rescue, recordings=tuple(sorted(set(tags))))
    return _with_device(inputs, helmet, settings, surveys), ""


def _plan(
    job: Job,
    surveys: Mapping[str, BagSurvey],
    helmets: Mapping[str, ImuHelmet],
    settings: GroundTruthConfig,
) -> _Plan:
    """What ``job`` is built with: a function of its survey and the root's helmets only."""
    survey = surveys.get(job.sequence_id or "")
    if survey is None or survey.error:
        return _Plan(None)  # no survey or an unreadable bag: the conversion says why
    derived: dict[str, DerivedInputs] = {}
    failures: dict[str, str] = {}
    for imu in job.topics:
        if imu not in helmets:
            continue
        inputs, failure = _imu_plan(survey, imu, helmets[imu], settings, surveys)
        if failure:
            failures[imu] = failure
        elif inputs is not None:
            derived[imu] = inputs
    if failures:
        n = len(surveys)
        notes = tuple(
            f"{imu}: calibration failed and no helmet calibration to use instead (fewer than "
            f"2 of the {n} recordings of the root calibrate it well); add recordings of the "
            "helmet to raw/ and prepare again"
            for imu in failures
        )
        error = "; ".join(f"{imu}: {why}" for imu, why in failures.items())
        return _Plan(None, notes, error, failures)
    return _Plan(derived)


def _planned_jobs(
    root: DatasetRoot,
    jobs: Sequence[Job],
    settings: GroundTruthConfig,
    workers: int,
    progress: bool,
) -> tuple[list[tuple[Job, _Plan]], dict[int, PrepareResult]]:
    """Every job with what its file is built with, from the surveys of the whole root.

    A job whose bag has no current survey yet and whose file can depend on no other
    recording (``survey.own_plan``) is built in the survey's pass, from the same read: the
    second value holds those results (job index -> result).
    """
    build = {str(job.sequence_id): job for job in jobs if job.bag.is_file()}
    surveys, built = survey_root(root, settings, build=build, workers=workers, progress=progress)
    topics = {imu for job in jobs for imu in job.topics}
    helmets = helmets_over(surveys, settings, topics)
    out, first = [], {}
    for i, job in enumerate(jobs):
        plan = _plan(job, surveys, helmets, settings)
        out.append((replace(job, derived=plan.derived), plan))
        if (result := built.get(str(job.sequence_id))) is not None:
            first[i] = result
    return out, first


def _built_already(job: Job, result: PrepareResult | None) -> bool:
    """The survey's pass built the file the plan asks for (or failed building it)."""
    if result is None:
        return False
    return result.error is not None or stale_reason_of(replace(job, force=False)) is None


def _prepare_jobs(
    root: DatasetRoot,
    jobs: Sequence[Job],
    settings: GroundTruthConfig,
    workers: int,
    progress: bool,
) -> list[PrepareResult]:
    """Survey the root, plan every job, build what is stale (see the module docstring)."""
    planned, first = _planned_jobs(root, jobs, settings, workers, progress)
    results: dict[int, PrepareResult] = {}
    runs: list[tuple[int, Job, str]] = []
    for i, (job, plan) in enumerate(planned):
        if plan.error is not None:
            seq = job.sequence_id or job.bag.stem
            results[i] = PrepareResult(
                seq, None, 0.0, {}, plan.error, plan.notes, plan.calibration_failures
            )
            continue
        if _built_already(job, first.get(i)):
            results[i] = first[i]
            continue
        why = rebuild_note(job, stale_reason_of(job))
        if why:
            logger.info("%s: %s", job.sequence_id, why)
        runs.append((i, job, why))
    done = run_jobs([job for _, job, _ in runs], workers, progress)
    for (i, _, why), result in zip(runs, done, strict=True):
        results[i] = replace(result, notes=(why, *result.notes)) if why else result
    return [results[i] for i in range(len(planned))]


def prepare_root(
    root: RootLike,
    sequences: Iterable[str] | str | None = None,
    *,
    settings: GroundTruthConfig | None = None,
    workers: int = 1,
    force: bool = False,
    progress: bool = True,
    download: bool = False,
) -> list[PrepareResult]:
    """Prepare raw bags of ``ROOT/raw`` into the settings' slot, in parallel processes.

    Args:
        root: Dataset root.
        sequences: Ids to prepare; None: every raw bag found.
        settings: Ground-truth settings (default :class:`GroundTruthConfig`); the files go to
            ``ROOT/prepared/<settings.fingerprint()>/``.
        workers: Processes (1: in this process).
        force: Rebuild up-to-date files too.
        progress: Show a tqdm progress bar.
        download: Fetch missing raw bags first (``helmetposer_data.download``).

    Returns:
        One result per sequence, registry order; failures are in ``result.error``.

    Raises:
        PrepareError: No raw bag, or none for a requested id (the message says how to get
            them), or a failed download.
        helmetposer_data.registry.RegistryError: An unknown sequence id.
    """
    root = as_root(root)
    settings = settings or GroundTruthConfig()
    ids = _select(root, sequences, download)
    return _prepare_jobs(root, _root_jobs(root, ids, settings, force), settings, workers, progress)


def _other_slots_note(root: DatasetRoot, seq_id: str, settings: GroundTruthConfig) -> str:
    notes = [
        f"with other settings ({slot.settings.describe() if slot.settings else 'unreadable'}) "
        f"in {slot.path}"
        for slot in root.slots()
        if seq_id in slot.sequences and slot.fingerprint != settings.fingerprint()
    ]
    legacy = root.legacy_prepared(seq_id)
    if legacy in root.unkeyed_files():
        notes.append(f"in the layout before settings slots ({legacy}, not used)")
    return f" (prepared {'; '.join(notes)})" if notes else ""


def _unavailable_error(
    root: DatasetRoot, settings: GroundTruthConfig, missing: list[str], stale: Mapping[str, str]
) -> PrepareError:
    names = ",".join(missing)
    details = []
    for seq_id in missing:
        if root.prepared(seq_id, settings).exists():
            details.append(f"{seq_id}: prepared file unusable, {stale[seq_id]}")
        elif note := _other_slots_note(root, seq_id, settings):
            details.append(f"{seq_id}{note}")
    detail = f" ({'; '.join(details)})" if details else ""
    return PrepareError(
        f"sequence(s) {names} not available under {root.path}: no raw bag in {root.raw_dir} "
        f"and no up-to-date prepared file in {root.slot_dir(settings)}{detail}. Get them with "
        f"`python -m helmetposer_data.download --root {root.path} --sequences {names}` (or "
        "`--from-dir DIR` to import bags you already have), or pass download=True"
    )


def ensure_prepared(
    root: RootLike,
    sequences: Iterable[str],
    settings: GroundTruthConfig | None = None,
    *,
    download: bool = False,
    workers: int = 1,
    progress: bool = False,
) -> dict[str, Path]:
    """Up-to-date prepared files of ``sequences`` built with ``settings``; prepares the rest.

    A file of the settings' slot is used when its key matches (and its bag, when present, is
    unchanged); otherwise it is (re)built from the raw bag. Files of other slots are never
    read or written.

    Args:
        root: Dataset root.
        sequences: Sequence ids (canonical, e.g. ``["A_w", "D_r"]``).
        settings: Ground-truth settings (default :class:`GroundTruthConfig`).
        download: Fetch raw bags that are needed and missing.
        workers: Processes for the conversions.
        progress: Show a tqdm bar while converting.

    Returns:
        Sequence id -> prepared file, in the order given.

    Raises:
        PrepareError: A sequence has neither an up-to-date file nor a raw bag (the message
            names the download command and any files built with other settings), or its
            download or conversion failed.
    """
    root = as_root(root)
    settings = settings or GroundTruthConfig()
    ids = list(sequences)
    paths = {s: root.prepared(s, settings) for s in ids}
    stale = {}
    jobs = [Job(root.raw(s), paths[s], s, settings, False) for s in ids]
    if root.raw_sequences() or root.surveyed(settings):
        root.ensure_slot(settings)
        # (a file the survey's pass can build from the same read is built here already)
        jobs = [job for job, _ in _planned_jobs(root, jobs, settings, workers, progress)[0]]
    for job in jobs:
        reason = stale_reason_of(job)  # the dataset-wide inputs too, where surveyed
        if reason is not None:
            stale[str(job.sequence_id)] = reason
    no_raw = [s for s in stale if not root.raw(s).is_file()]
    if no_raw and download:
        _download(root, no_raw)
        no_raw = [s for s in no_raw if not root.raw(s).is_file()]
    if no_raw:
        raise _unavailable_error(root, settings, no_raw, stale)
    if not stale:
        return paths
    for seq_id, reason in stale.items():
        logger.info("preparing %s (%s)", seq_id, reason)
    results = _prepare_jobs(
        root, _root_jobs(root, stale, settings, False), settings, workers, progress
    )
    failed = [r for r in results if r.error]
    if failed:
        raise PrepareError(
            "preparing failed: " + "; ".join(f"sequence {r.sequence_id}: {r.error}" for r in failed)
        )
    return paths
