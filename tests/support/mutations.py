"""Deliberate faults for the mutation check (``benchmarks/mutation_check.py``, docs/TESTING.md).

Loaded by ``tests/conftest.py`` only when ``HELMETPOSER_MUTATION`` is set; nothing here runs
in a normal test session and no production module carries a hook. Each mutation replaces a
function in the package by a wrapper that breaks its output, in every module that bound the
original (``from X import f`` included), before the test modules are imported:

- ``labels``: every label from ``compute_ground_truth`` (per-window and denoised) shifted by
  +0.1 m/s^2 and +5 mrad/s;
- ``time_offset``: every estimated calibration's time offset (``groundtruth.calibration.
  calibrate``) wrong by +0.5 ms;
- ``truth_rows``: the baselines' truth rows (``baselines.evaluate.true_window_bias``) scaled
  by -3 and shifted by 7 windows;
- ``se_dof``: the intrinsics' standard errors with the block count's degrees of freedom
  (``groundtruth.intrinsics._solver.effective_dof`` returns ``G - 1``: before version 6).

Subprocesses that the tests start (the command lines) run unmutated: the check is about the
tests that compare in-process results with an independent truth.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import sys
from collections.abc import Callable
from typing import Any

#: The environment variable that selects a mutation.
MUTATION_ENV = "HELMETPOSER_MUTATION"
#: The label shift of the ``labels`` mutation (issue 18).
LABEL_SHIFT = (0.1, 5e-3)
#: The time-offset error of the ``time_offset`` mutation [s].
TIME_OFFSET_ERROR_S = 5e-4


def _replace_everywhere(module_name: str, attribute: str, make: Callable[[Any], Any]) -> None:
    module = importlib.import_module(module_name)
    original = getattr(module, attribute)
    mutated = make(original)
    for loaded in list(sys.modules.values()):
        namespace = getattr(loaded, "__dict__", None)
        if not isinstance(namespace, dict):
            continue
        for name, value in list(namespace.items()):
            if value is original:
                namespace[name] = mutated
    setattr(module, attribute, mutated)


def _shift_labels(original: Callable[..., Any]) -> Callable[..., Any]:
    d_acc, d_gyro = LABEL_SHIFT

    def compute_ground_truth(*args: Any, **kwargs: Any) -> Any:
        gt = original(*args, **kwargs)
        biases = dataclasses.replace(
            gt.biases, bias_acc=gt.biases.bias_acc + d_acc, bias_gyro=gt.biases.bias_gyro + d_gyro
        )
        return dataclasses.replace(
            gt,
            biases=biases,
            bias_acc_denoised=gt.bias_acc_denoised + d_acc,
            bias_gyro_denoised=gt.bias_gyro_denoised + d_gyro,
        )

    return compute_ground_truth


def _offset_time(original: Callable[..., Any]) -> Callable[..., Any]:
    def calibrate(*args: Any, **kwargs: Any) -> Any:
        cal = original(*args, **kwargs)
        return dataclasses.replace(cal, time_offset_s=cal.time_offset_s + TIME_OFFSET_ERROR_S)

    return calibrate


def _break_truth_rows(original: Callable[..., Any]) -> Callable[..., Any]:
    import numpy as np

    def true_window_bias(*args: Any, **kwargs: Any) -> Any:
        rows = original(*args, **kwargs)
        return None if rows is None else -3.0 * np.roll(rows, 7, axis=0)

    return true_window_bias


def _block_count_dof(original: Callable[..., Any]) -> Callable[..., Any]:
    import numpy as np

    def effective_dof(shift_variance: Any) -> Any:
        v = np.asarray(shift_variance)
        return np.full(v.shape[1], v.shape[0] - 1.0)

    return effective_dof


MUTATIONS: dict[str, tuple[str, str, Callable[[Any], Any]]] = {
    "labels": ("helmetposer_data.groundtruth.pipeline", "compute_ground_truth", _shift_labels),
    "time_offset": ("helmetposer_data.groundtruth.calibration", "calibrate", _offset_time),
    "truth_rows": ("baselines.evaluate", "true_window_bias", _break_truth_rows),
    "se_dof": (
        "helmetposer_data.groundtruth.intrinsics._solver",
        "effective_dof",
        _block_count_dof,
    ),
}


def apply(name: str) -> None:
    """Apply the mutation ``name`` (one of :data:`MUTATIONS`) to the loaded package."""
    if name not in MUTATIONS:
        raise SystemExit(f"{MUTATION_ENV}={name!r}: choose one of {', '.join(MUTATIONS)}")
    module_name, attribute, make = MUTATIONS[name]
    # Import what binds the function by name first, so the sweep reaches it.
    for dependent in (
        "helmetposer_data.groundtruth",
        "helmetposer_data.groundtruth._stages",
        "helmetposer_data.groundtruth.pipeline",
        "helmetposer_data.cache.build",
        "helmetposer_data.prepare",
        "baselines.evaluate",
    ):
        importlib.import_module(dependent)
    _replace_everywhere(module_name, attribute, make)


def pytest_configure(config: Any) -> None:
    """Pytest hook: apply the mutation named by the environment variable."""
    apply(os.environ[MUTATION_ENV])
