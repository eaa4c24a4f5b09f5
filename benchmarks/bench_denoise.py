"""The denoised bias track and the causal track: step response and changes of motion.

Issue 10 f. Three measurements, printed as markdown tables (docs/GROUNDTRUTH.md):

1. **Step response** on constructed label series: 300 s of 0.5 s windows, a bias step of
   known size at 150 s, label noise of unit RMS with the labels' lag-1 correlation (-0.4,
   shared window boundaries), averaged over many noise draws. For the two-sided denoised
   track (``biases.denoise_biases``, its robust default and the plain kernel
   ``robust_iterations=0``) and the causal track (``causal.causal_track``, Huber default and
   plain): the mean response's 10 % and 90 % crossing times (relative to the step), the
   10-90 % rise time, overshoot and anticipation (the largest excursion beyond the final
   value after the step / below the initial value before it, % of the step), and the RMS
   error within 30 s of the step.
2. **Walk -> pause -> walk**, constructed: the label noise drops to 0.3 of the walking one
   during the pause, and the label's mean (the effective error) shifts by ``shift`` there.
   Mean robust weight per segment (two-sided: the Tukey weights of the final fit's residuals,
   i.e. those a further pass would use; causal: the Huber weights it gave) and the error
   against the truth in the pause, in the walk within 10 s of a change, and far from one.
3. **The twin** (``synthetic.generate_sequence``, realistic, every effect on): per-window
   errors against the simulated effective error (what an Eq. 10 solve finds) and the additive
   bias, binned by the distance of the window to the nearest pause (``motion/pauses``,
   slow-down to speed-up) and for the windows touching a turn-around.

4. With ``--sweep``: the causal track's time constant, ``prev_bias`` against the effective
   error and against the denoised target, on the twin (A_w, A_r, both IMUs).
5. With ``--timescale``: the denoised track's timescale against the delivered truth, on the
   noise-only twin (A_w, A_r, B_c, both IMUs).

Usage:
    python benchmarks/bench_denoise.py [--realizations 200] [--duration 300] [--seeds 0 1]
    python benchmarks/bench_denoise.py --skip-twin --sweep
    python benchmarks/bench_denoise.py --skip-twin --timescale  # the denoised track's timescale
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from helmetposer_data import synthetic
from helmetposer_data.bag import AccUnit, read_sequence
from helmetposer_data.causal import causal_timescale, causal_track, previous_estimates
from helmetposer_data.config import DEFAULT_DENOISE_TIMESCALE_S, GroundTruthConfig
from helmetposer_data.groundtruth import GroundTruth, compute_ground_truth
from helmetposer_data.groundtruth.biases import denoise_biases
from helmetposer_data.robust import robust_std

DT = 0.5  # window length [s]
SIGMA = DEFAULT_DENOISE_TIMESCALE_S
T_CAUSAL = causal_timescale(SIGMA)
IMUS = {"livox": "/livox/imu", "vectornav": "/vectorNAV/IMU"}
ACC_UNITS: dict[str, AccUnit] = {"livox": "g", "vectornav": "m/s^2"}
TUKEY_C = 4.685  # as biases.denoise_biases

Track = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def two_sided(t: np.ndarray, y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return denoise_biases(t, y, valid, timescale_s=SIGMA)


def two_sided_plain(t: np.ndarray, y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return denoise_biases(t, y, valid, timescale_s=SIGMA, robust_iterations=0)


def causal(t: np.ndarray, y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return causal_track(t, y, valid, timescale_s=T_CAUSAL).estimate


def causal_plain(t: np.ndarray, y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return causal_track(t, y, valid, timescale_s=T_CAUSAL, huber_k=np.inf).estimate


TRACKS: dict[str, Track] = {
    f"denoised (two-sided, sigma {SIGMA:g} s, robust)": two_sided,
    "denoised, plain kernel (robust_iterations=0)": two_sided_plain,
    f"causal (T {T_CAUSAL:g} s, Huber {2.5:g})": causal,
    "causal, plain (huber_k=inf)": causal_plain,
}


def label_noise(n: int, columns: int, rng: np.random.Generator) -> np.ndarray:
    """Unit-RMS noise with lag-1 correlation -0.4: boundary differences plus white noise."""
    boundary = rng.normal(size=(n + 1, columns))
    white = rng.normal(size=(n, columns))
    return (np.diff(boundary, axis=0) + np.sqrt(0.5) * white) / np.sqrt(2.5)


# --------------------------------------------------------------------------- 1. steps


def _crossing(t: np.ndarray, y: np.ndarray, level: float, start: int, step: int) -> float:
    """Time where ``y`` crosses ``level``, searching from index ``start`` in direction ``step``.

    Linear interpolation between the two windows around the crossing.
    """
    i = start
    below = y[i] < level
    while 0 <= i + step < y.size and (y[i + step] < level) == below:
        i += step
    j = i + step
    if not 0 <= j < y.size:
        return float("nan")
    return float(t[i] + (level - y[i]) / (y[j] - y[i]) * (t[j] - t[i]))


def _shape(t: np.ndarray, response: np.ndarray) -> tuple[float, float, float]:
    """10 %, 50 % and 90 % crossing times of a unit step response around its 50 % point."""
    mid = int(np.flatnonzero(response >= 0.5)[0])
    t50 = _crossing(t, response, 0.5, mid, -1)
    return _crossing(t, response, 0.1, mid, -1), t50, _crossing(t, response, 0.9, mid - 1, 1)


def step_table(realizations: int, seed: int) -> list[str]:
    n, step_at = 600, 150.0
    t = DT * np.arange(n) + DT / 2
    valid = np.ones(n, bool)
    unit = (t >= step_at).astype(float)[:, None]
    near = np.abs(t - step_at) <= 30.0
    rows = [
        "| step / label noise | track | t10 [s] | t50 [s] | t90 [s] | rise 10-90 [s] | "
        "undershoot | overshoot | RMS within 30 s [noise] |",
        "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    rng = np.random.default_rng(seed)
    for size in (0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0):
        noise = label_noise(n, realizations, rng)
        if size == 0.0:  # the noise-free step of 1: the filters' own shapes
            noise, height = np.zeros((n, 1)), 1.0
        else:
            height = size
        for name, track in TRACKS.items():
            with np.errstate(over="ignore"):  # biases' Tukey weights at a zero noise scale
                with_step = track(t, noise + height * unit, valid)
                without = track(t, noise, valid)
            # paired draws: the response to the step, the noise's own wiggles taken out
            response = (with_step - without).mean(axis=1) / height
            t10, t50, t90 = (x - step_at for x in _shape(t, response))
            after = t >= step_at
            over = max(0.0, float(response[after].max() - 1.0))
            under = max(0.0, float(-response[~after].min()))
            err = with_step - height * unit
            rms = "-" if size == 0.0 else f"{np.sqrt(np.mean(err[near] ** 2)):.3f}"
            label = "1, noise-free" if size == 0.0 else f"{size:g}"
            rows.append(
                f"| {label} | {name} | {t10:+.1f} | {t50:+.1f} | {t90:+.1f} | {t90 - t10:.1f} | "
                f"{100 * under:.1f} % | {100 * over:.1f} % | {rms} |"
            )
    return [
        f"Constructed labels: 300 s of {DT} s windows, step at 150 s, label noise of unit RMS "
        f"(lag-1 -0.4). Response: the mean over {realizations} noise draws of the track with "
        "the step minus the track of the same draw without it (one draw of zero noise for the "
        "noise-free step). t10 / t50 / t90: where it crosses 10 / 50 / 90 % of the step, "
        "relative to the step; undershoot / overshoot: its largest excursion below 0 before "
        "the step / above 1 after it, % of the step; RMS: error of the track against the "
        "step within 30 s of it, in noise units.",
        "",
        *rows,
    ]


# --------------------------------------------------------------------------- 2. pauses


def tukey_weights(residual: np.ndarray, use: np.ndarray | None = None) -> np.ndarray:
    """Tukey biweight per column from the residuals (as ``biases.denoise_biases`` does).

    The scale is the MAD of the residuals of the rows in ``use`` (default all).
    """
    rows = np.ones(residual.shape[0], bool) if use is None else use
    scale = robust_std(residual[rows], axis=0, center=False)
    u = residual / (TUKEY_C * np.where(scale > 0, scale, 1.0))
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def pause_table(realizations: int, seed: int) -> list[str]:
    rows = [
        "| pause [s] | shift in pause | track | weight walk / pause | RMS pause | "
        "RMS walk <= 10 s from a change | RMS walk far |",
        "| ---: | ---: | --- | --- | ---: | ---: | ---: |",
    ]
    rng = np.random.default_rng(seed)
    n = 600
    t = DT * np.arange(n) + DT / 2
    valid = np.ones(n, bool)
    for pause_s in (4.0, 30.0, 120.0):
        start = 150.0 - pause_s / 2
        pause = (t >= start) & (t < start + pause_s)
        distance = np.maximum(start - t, t - (start + pause_s))
        near = ~pause & (distance <= 10.0)
        far = ~pause & (distance > 30.0) & (t > 30.0) & (t < 270.0)
        for shift in (0.0, 1.0):
            truth = np.where(pause, shift, 0.0)
            noise = label_noise(n, realizations, rng) * np.where(pause, 0.3, 1.0)[:, None]
            y = truth[:, None] + noise
            for name, track in TRACKS.items():
                if "plain" in name:
                    continue
                est = track(t, y, valid)
                if name.startswith("causal"):
                    weights = causal_track(t, y, valid, timescale_s=T_CAUSAL).weight
                else:
                    weights = tukey_weights(y - est)
                err = est - truth[:, None]

                def rms(mask: np.ndarray, err: np.ndarray = err) -> str:
                    return f"{np.sqrt(np.mean(err[mask] ** 2)):.3f}"

                rows.append(
                    f"| {pause_s:g} | {shift:g} | {name.split(' (')[0]} | "
                    f"{weights[~pause].mean():.2f} / {weights[pause].mean():.2f} | "
                    f"{rms(pause)} | {rms(near)} | {rms(far)} |"
                )
    return [
        f"Constructed walk -> pause -> walk, 300 s, pause centred at 150 s; walking label "
        f"noise 1 (lag-1 -0.4), 0.3 in the pause, where the true value shifts by `shift`; "
        f"{realizations} draws. Errors against the truth (in walking-noise units).",
        "",
        *rows,
    ]


# --------------------------------------------------------------------------- 3. twin


def window_mean(x: np.ndarray, gt: GroundTruth) -> np.ndarray:
    """Interval-midpoint mean of a per-sample truth array over each window (labels.py)."""
    return gt.windows.midpoint_mean(np.asarray(x, dtype=float)[gt.imu_index])


def _bins(t0: np.ndarray, t1: np.ndarray, pauses: np.ndarray, turns: np.ndarray) -> np.ndarray:
    """Bin name of every window by its distance to the nearest pause."""
    distance = np.full(t0.shape, np.inf)
    inside = np.zeros(t0.shape, bool)
    for a, b in pauses:
        inside |= (t1 >= a) & (t0 <= b)
        distance = np.minimum(distance, np.maximum(a - t1, t0 - b))
    touching_turn = np.zeros(t0.shape, bool)
    for a, b in turns:
        touching_turn |= (t1 >= a) & (t0 <= b)
    out = np.where(distance <= 5.0, "0-5 s from a pause", "> 15 s from a pause")
    out = np.where((distance > 5.0) & (distance <= 15.0), "5-15 s from a pause", out)
    out = np.where(inside, "in a pause (no turn)", out)
    return np.where(touching_turn, "in a turn-around", out)


BIN_ORDER = (
    "in a turn-around",
    "in a pause (no turn)",
    "0-5 s from a pause",
    "5-15 s from a pause",
    "> 15 s from a pause",
)


def twin_table(duration: float, seeds: list[int]) -> list[str]:
    scratch = tempfile.TemporaryDirectory(prefix="bench_denoise_")  # deleted on return
    root = Path(scratch.name)
    collected: dict[str, dict[str, list[np.ndarray]]] = {imu: {} for imu in IMUS}
    for seed in seeds:
        for sequence_id in ("A_w", "A_r", "B_c"):
            paths = synthetic.generate_sequence(
                root / str(seed), sequence_id, duration_s=duration, seed=seed
            )
            truth = synthetic.load_truth(paths.truth)
            rec = read_sequence(paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
            config = GroundTruthConfig(gravity=truth.gravity)
            pauses = np.asarray(truth["motion/pauses"]).reshape(-1, 2)
            turns = np.asarray(truth["motion/turnarounds"]).reshape(-1, 2)
            for imu in IMUS:
                gt = compute_ground_truth(rec.imus[imu], rec.vicon, config)
                _collect(collected[imu], gt, truth, imu, pauses, turns)
    header = (
        "| IMU | windows | n | label vs eff. | denoised vs eff. | causal prev vs eff. | "
        "denoised vs bias | causal prev vs bias | causal prev vs denoised | Tukey / Huber weight |"
    )
    rows = [header, "| --- | --- | ---: | --- | --- | --- | --- | --- | --- | --- |"]
    for imu, by_bin in collected.items():
        for name in BIN_ORDER:
            if name not in by_bin:
                continue
            data = np.vstack(by_bin[name])  # columns: see _collect
            rows.append(f"| {imu} | {name} | {data.shape[0]} | " + _twin_cells(data) + " |")
    return [
        f"The realistic twin, A_w (walking), A_r (running), B_c (stairs), {duration:g} s, seeds "
        f"{', '.join(map(str, seeds))}; valid windows with a valid predecessor, the first and "
        "last 30 s left out (edges). RMS acc [m/s^2] / gyro [rad/s] (mean over axes) against "
        "the simulated effective error (eff.: what an Eq. 10 solve finds, bias plus intrinsic "
        "and temperature terms) and the additive bias. causal prev: the dataset's "
        "`prev_bias` with label='denoised' (windows <= k-1).",
        "",
        *rows,
    ]


def _collect(
    into: dict[str, list[np.ndarray]],
    gt: GroundTruth,
    truth: synthetic.SyntheticTruth,
    imu: str,
    pauses: np.ndarray,
    turns: np.ndarray,
) -> None:
    label = np.hstack([gt.biases.bias_acc, gt.biases.bias_gyro])
    denoised = np.hstack([gt.bias_acc_denoised, gt.bias_gyro_denoised])
    effective = np.hstack(
        [window_mean(truth[f"{imu}/error_acc"], gt), window_mean(truth[f"{imu}/error_gyro"], gt)]
    )
    bias = np.hstack(
        [window_mean(truth[f"{imu}/bias_acc"], gt), window_mean(truth[f"{imu}/bias_gyro"], gt)]
    )
    w = gt.windows
    track = causal_track(w.t1, label, gt.valid, timescale_s=T_CAUSAL)
    prev = previous_estimates(track.estimate)
    # the Huber weight window k-1's label got (finite wherever window k-1 is valid)
    huber = np.nan_to_num(previous_estimates(track.weight), nan=1.0)
    tukey = tukey_weights(np.where(gt.valid[:, None], label - denoised, 0.0), gt.valid)
    ok = gt.valid & np.concatenate([[False], gt.valid[:-1]])
    ok &= (w.t0 > w.t0[0] + 30.0) & (w.t1 < w.t1[-1] - 30.0)
    bins = _bins(w.t0, w.t1, pauses, turns)
    columns = np.hstack(
        [
            label - effective,
            denoised - effective,
            prev - effective,
            denoised - bias,
            prev - bias,
            prev - denoised,
            tukey.mean(axis=1, keepdims=True),
            huber.mean(axis=1, keepdims=True),
        ]
    )
    for name in np.unique(bins[ok]):
        into.setdefault(str(name), []).append(columns[ok & (bins == name)])


def _twin_cells(data: np.ndarray) -> str:
    cells = []
    for block in range(6):
        err = data[:, 6 * block : 6 * block + 6]
        rms = np.sqrt(np.mean(err**2, axis=0))
        cells.append(f"{rms[:3].mean():.4f} / {rms[3:].mean():.1e}")
    cells.append(f"{data[:, 36].mean():.2f} / {data[:, 37].mean():.2f}")
    return " | ".join(cells)


def sweep_table(duration: float, seed: int) -> list[str]:
    """The causal track's time constant: ``prev_bias`` against the effective error and target."""
    constants = (2.5, 5.0, SIGMA / np.sqrt(2), SIGMA, np.sqrt(np.pi) * SIGMA)
    scratch = tempfile.TemporaryDirectory(prefix="bench_denoise_sweep_")  # deleted on return
    root = Path(scratch.name)
    rows = [
        "| sequence | IMU | vs | " + " | ".join(f"T {c:.1f} s" for c in constants) + " |",
        "| --- | --- | --- |" + " ---: |" * len(constants),
    ]
    for sequence_id in ("A_w", "A_r"):
        paths = synthetic.generate_sequence(root, sequence_id, duration_s=duration, seed=seed)
        truth = synthetic.load_truth(paths.truth)
        rec = read_sequence(paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
        config = GroundTruthConfig(gravity=truth.gravity)
        for imu in IMUS:
            gt = compute_ground_truth(rec.imus[imu], rec.vicon, config)
            label = np.hstack([gt.biases.bias_acc, gt.biases.bias_gyro])
            references = {
                "effective error": np.hstack(
                    [
                        window_mean(truth[f"{imu}/error_acc"], gt),
                        window_mean(truth[f"{imu}/error_gyro"], gt),
                    ]
                ),
                "denoised (target)": np.hstack([gt.bias_acc_denoised, gt.bias_gyro_denoised]),
            }
            ok = gt.valid & np.concatenate([[False], gt.valid[:-1]])
            ok &= gt.windows.t0 > gt.windows.t0[0] + 20.0
            for name, reference in references.items():
                cells = []
                for constant in constants:
                    track = causal_track(gt.windows.t1, label, gt.valid, timescale_s=constant)
                    err = previous_estimates(track.estimate)[ok] - reference[ok]
                    rms = np.sqrt(np.mean(err**2, axis=0))
                    cells.append(f"{rms[:3].mean():.2e} / {rms[3:].mean():.2e}")
                rows.append(f"| {sequence_id} | {imu} | {name} | " + " | ".join(cells) + " |")
    return [
        f"The realistic twin, {duration:g} s, seed {seed}: RMS acc [m/s^2] / gyro [rad/s] (mean "
        "over axes) of the causal `prev_bias` for time constants T (sigma / sqrt 2, sigma, "
        "sqrt(pi) sigma among them; sigma = 10 s), valid windows with a valid predecessor after "
        "the first 20 s.",
        "",
        *rows,
    ]


def _rms_cell(err: np.ndarray) -> str:
    """``acc / gyro``: RMS over windows, mean over axes, of (n, 6) errors."""
    rms = np.sqrt(np.mean(err**2, axis=0))
    return f"{rms[:3].mean():.2e} / {rms[3:].mean():.2e}"


def timescale_table(duration: float, seed: int) -> list[str]:
    """The denoised track's timescale on the noise-only twin against the delivered truth.

    The noise-only twin (``RealismConfig.basic()``: no intrinsics, so the truth is the slowly
    walking bias alone) asks what the track is for: how fast a bias it can follow through
    the label noise. On the realistic twin the truth also holds the motion-dependent
    intrinsic error, which a smoother of labels cannot follow at any timescale.
    """
    from helmetposer_data.synthetic.labels import delivered_truth

    timescales = (2.5, 5.0, 10.0, 20.0, 30.0, 60.0)
    scratch = tempfile.TemporaryDirectory(prefix="bench_denoise_timescale_")  # deleted on return
    root = Path(scratch.name)
    rows = [
        "| sequence | IMU | label | " + " | ".join(f"{c:g} s" for c in timescales) + " |",
        "| --- | --- | --- |" + " ---: |" * len(timescales),
    ]
    for sequence_id in ("A_w", "A_r", "B_c"):
        paths = synthetic.generate_sequence(
            root,
            sequence_id,
            duration_s=duration,
            seed=seed,
            realism=synthetic.RealismConfig.basic(),
        )
        truth = synthetic.load_truth(paths.truth)
        rec = read_sequence(paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
        config = GroundTruthConfig(gravity=truth.gravity)
        for imu in IMUS:
            gt = compute_ground_truth(rec.imus[imu], rec.vicon, config)
            tr = delivered_truth(truth, imu, gt.calibration, gt.windows, t=gt.t)
            reference = np.hstack([tr.bias_acc, tr.bias_gyro])
            label = np.hstack([gt.biases.bias_acc, gt.biases.bias_gyro])
            v = gt.valid
            cells = []
            for timescale in timescales:
                track = denoise_biases(gt.windows.t_mid, label, v, timescale_s=timescale)
                cells.append(_rms_cell(track[v] - reference[v]))
            first = _rms_cell(label[v] - reference[v])
            rows.append(f"| {sequence_id} | {imu} | {first} | " + " | ".join(cells) + " |")
    return [
        f"The noise-only twin, {duration:g} s, seed {seed}: RMS acc [m/s^2] / gyro [rad/s] (mean "
        "over axes, valid windows) against the delivered truth (the label Eq. 10 finds from the "
        "noise-free measurement in the delivered frame); `label`: the per-window labels, then "
        f"the denoised track at each timescale (default {DEFAULT_DENOISE_TIMESCALE_S:g} s).",
        "",
        *rows,
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--realizations", type=int, default=200, help="noise draws")
    parser.add_argument("--duration", type=float, default=300.0, help="twin length [s]")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="twin seeds")
    parser.add_argument("--skip-twin", action="store_true", help="constructed series only")
    parser.add_argument("--sweep", action="store_true", help="also sweep the causal T")
    parser.add_argument(
        "--timescale", action="store_true", help="also sweep the denoised track's timescale"
    )
    parser.add_argument("--md", type=Path, help="also write the tables to this file")
    args = parser.parse_args()
    lines = [
        "## 1. Step response",
        "",
        *step_table(args.realizations, seed=0),
        "",
        "## 2. Walk -> pause -> walk (constructed)",
        "",
        *pause_table(args.realizations, seed=1),
    ]
    if not args.skip_twin:
        lines += [
            "",
            "## 3. Changes of motion on the twin",
            "",
            *twin_table(args.duration, args.seeds),
        ]
    if args.sweep:
        lines += ["", "## 4. The causal time constant", "", *sweep_table(args.duration, 0)]
    if args.timescale:
        lines += ["", "## 5. The denoised track's timescale", ""]
        lines += timescale_table(args.duration, 0)
    text = "\n".join(lines)
    print(text)
    if args.md:
        args.md.write_text(text + "\n")


if __name__ == "__main__":
    main()
