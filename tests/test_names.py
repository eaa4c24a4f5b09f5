"""Issue 16 names: each old spelling still works for one release, warns naming the new one,
and gives the same result; the fingerprints (and so the prepared slots) did not move."""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from baselines.options import add_sample_options, sample_changes
from helmetposer_data.cache import open_sequence
from helmetposer_data.cache.key import key_mismatch
from helmetposer_data.config import (
    PIPELINE_VERSION,
    ConfigError,
    GroundTruthConfig,
    SampleSettings,
    migrate_settings_file,
    read_settings_file,
    sample_kind,
    settings_from_json,
)
from helmetposer_data.dataset import DatasetError, HelmetPoserDataset
from helmetposer_data.options import add_groundtruth_options, groundtruth_from_options
from tests.support.fixtures import build_root, prepared

CORRECTED = GroundTruthConfig(intrinsics="estimate", corrected_labels=True)
SETTINGS = [GroundTruthConfig(), GroundTruthConfig(intrinsics="estimate"), CORRECTED]


@pytest.fixture(scope="module")
def synthetic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_root(tmp_path_factory.getbasetemp())


def _old_spelling(config: GroundTruthConfig) -> dict[str, object]:
    """The config as an older release wrote it (``label_kind``, no ``corrected_labels``)."""
    fields = config.to_dict()
    fields["label_kind"] = "corrected" if fields.pop("corrected_labels") else "paper"
    return fields


@pytest.mark.parametrize("config", SETTINGS, ids=["default", "intrinsics", "corrected"])
def test_fingerprint_is_the_former_one(config: GroundTruthConfig) -> None:
    """The fingerprint as the release before the rename computed it (its code, written out)."""
    payload = {"pipeline_version": PIPELINE_VERSION, **_old_spelling(config)}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=float)
    assert config.fingerprint() == hashlib.sha256(text.encode()).hexdigest()[:12]


def test_label_kind_keyword_warns_and_means_corrected_labels() -> None:
    with pytest.warns(DeprecationWarning, match="corrected_labels=True"):
        old = GroundTruthConfig(intrinsics="estimate", label_kind="corrected")
    assert old == CORRECTED and old.fingerprint() == CORRECTED.fingerprint()
    with pytest.warns(DeprecationWarning, match="corrected_labels=False"):
        assert GroundTruthConfig(label_kind="paper") == GroundTruthConfig()
    with pytest.warns(DeprecationWarning, match="label_kind"):
        assert (
            replace(GroundTruthConfig(intrinsics="estimate"), label_kind="corrected") == CORRECTED
        )
    with pytest.raises(ConfigError, match="label_kind 'both' is not one of"):
        GroundTruthConfig(label_kind="both")
    with pytest.warns(DeprecationWarning), pytest.raises(ConfigError, match="needs intrinsics"):
        GroundTruthConfig(label_kind="corrected")


def test_label_kind_attribute_warns() -> None:
    with pytest.warns(DeprecationWarning, match="label_kind is now corrected_labels"):
        assert CORRECTED.label_kind == "corrected"
    with pytest.warns(DeprecationWarning):
        assert GroundTruthConfig().label_kind == "paper"


def test_corrected_labels_is_a_bool() -> None:
    with pytest.raises(ConfigError, match="corrected_labels must be a bool"):
        GroundTruthConfig(intrinsics="estimate", corrected_labels="corrected")  # type: ignore[arg-type]
    assert "label_kind" not in GroundTruthConfig().to_dict()


@pytest.mark.parametrize("config", SETTINGS, ids=["default", "intrinsics", "corrected"])
def test_old_settings_dicts_and_json_read_the_same(config: GroundTruthConfig) -> None:
    old = _old_spelling(config)
    with pytest.warns(DeprecationWarning, match="corrected_labels"):
        assert GroundTruthConfig.from_dict(old) == config
    with pytest.warns(DeprecationWarning, match="written by an older release"):
        assert settings_from_json(json.dumps({"settings": old}), where="attr") == config
    with pytest.warns(DeprecationWarning), pytest.raises(ConfigError, match="disagree"):
        GroundTruthConfig.from_dict({**old, "corrected_labels": not config.corrected_labels})


def test_old_settings_file_warns_then_migrates(tmp_path: Path) -> None:
    """A slot's settings.json of an older release: readable (warns), then rewritten once."""
    file = tmp_path / "settings.json"
    slot = {"fingerprint": CORRECTED.fingerprint(), "settings": _old_spelling(CORRECTED)}
    file.write_text(json.dumps(slot))
    with pytest.warns(DeprecationWarning, match="migrate_settings_file"):
        assert read_settings_file(file) == CORRECTED
    assert migrate_settings_file(file) is True
    data = json.loads(file.read_text())
    assert data["fingerprint"] == CORRECTED.fingerprint() and "label_kind" not in data["settings"]
    assert read_settings_file(file) == CORRECTED  # no warning: errors would fail here
    assert migrate_settings_file(file) is False
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps(_old_spelling(GroundTruthConfig())))
    assert migrate_settings_file(plain) is True
    assert json.loads(plain.read_text()) == json.loads(json.dumps(GroundTruthConfig().to_dict()))


def _as_older_release(path: Path) -> None:
    """Rewrite a prepared file's settings attributes the way an older release wrote them."""
    with h5py.File(path, "r+") as f:
        for node in [f, *(f["imu"][name] for name in f["imu"])]:
            if "config_json" in node.attrs:
                stored = GroundTruthConfig.from_dict(json.loads(node.attrs["config_json"]))
                node.attrs["config_json"] = json.dumps(_old_spelling(stored))


def test_prepared_file_of_an_older_release_stays_readable(
    synthetic_root: Path, tmp_path: Path
) -> None:
    current = prepared(synthetic_root, "A_w")
    old = tmp_path / "A_w.h5"
    shutil.copy(current, old)
    _as_older_release(old)
    with h5py.File(old) as f:
        assert "label_kind" in f.attrs["config_json"]
        with pytest.warns(DeprecationWarning, match="label_kind"):
            assert key_mismatch(dict(f.attrs)) is None  # same fingerprint: not stale
        assert key_mismatch(dict(f.attrs), settings=GroundTruthConfig()) is None
    with pytest.warns(DeprecationWarning, match="label_kind"):
        imu = open_sequence(old).imu("livox")
    same = open_sequence(current).imu("livox")
    np.testing.assert_array_equal(imu.bias_acc, same.bias_acc)
    assert imu.config == same.config


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ({"kind": "window"}, {"kind": "preintegration"}),
        ({"label": "window"}, {"label": "per_window"}),
        ({"label": "denoised"}, {"label": "denoised_track"}),
        ({"label": "corrected"}, {"label": "intrinsics_corrected"}),
    ],
)
def test_old_sample_values_warn_and_map(old: dict[str, str], new: dict[str, str]) -> None:
    (field, value), (_, renamed) = *old.items(), *new.items()
    with pytest.warns(DeprecationWarning, match=f"{field}={renamed!r}"):
        assert SampleSettings(**old) == SampleSettings(**new)  # type: ignore[arg-type]
    with pytest.warns(DeprecationWarning, match=f"saved SampleSettings {field}={value!r}"):
        assert SampleSettings.from_dict({**SampleSettings().to_dict(), **old}) == SampleSettings(
            **new  # type: ignore[arg-type]
        )


def test_sample_kind_names() -> None:
    assert sample_kind(" LSTM ") == "lstm"
    with pytest.warns(DeprecationWarning, match="sample='preintegration'"):
        assert sample_kind("window") == "preintegration"
    with pytest.raises(ConfigError, match="not one of"):
        sample_kind("windows")


def _same_samples(a: HelmetPoserDataset, b: HelmetPoserDataset) -> None:
    assert len(a) == len(b) > 0
    for i in range(0, len(a), max(1, len(a) // 25)):
        (xa, ya), (xb, yb) = a[i], b[i]
        assert list(xa) == list(xb) and all(torch.equal(xa[k], xb[k]) for k in xa)  # type: ignore[call-overload]
        assert torch.equal(ya, yb)  # type: ignore[arg-type]


def test_dataset_old_kind_and_label_give_the_same_samples(synthetic_root: Path) -> None:
    with pytest.warns(DeprecationWarning, match="sample='preintegration'") as caught:
        old = HelmetPoserDataset(synthetic_root, sequences="A_w", sample="window")
    assert caught[0].filename == __file__  # points at the caller
    _same_samples(old, HelmetPoserDataset(synthetic_root, sequences="A_w", sample="preintegration"))
    for before, after in (("window", "per_window"), ("denoised", "denoised_track")):
        with pytest.warns(DeprecationWarning, match=after):
            sample = SampleSettings("lstm", history=8, label=before)  # type: ignore[arg-type]
        old = HelmetPoserDataset(synthetic_root, sequences="A_w", sample=sample)
        new = HelmetPoserDataset(
            synthetic_root, sequences="A_w", sample=SampleSettings("lstm", history=8, label=after)
        )
        _same_samples(old, new)
        assert old.stats == new.stats


def test_intrinsics_corrected_label_names_the_setting(synthetic_root: Path) -> None:
    sample = SampleSettings("lstm", history=8, label="intrinsics_corrected")
    with pytest.raises(DatasetError, match="corrected_labels=True"):
        HelmetPoserDataset(synthetic_root, sequences="A_w", sample=sample)


def _groundtruth(args: list[str]) -> GroundTruthConfig:
    parser = argparse.ArgumentParser()
    add_groundtruth_options(parser)
    return groundtruth_from_options(parser.parse_args(args))


def test_label_kind_option_warns_and_means_corrected_labels() -> None:
    assert _groundtruth(["--intrinsics", "estimate", "--corrected-labels"]) == CORRECTED
    with pytest.warns(DeprecationWarning, match="--label-kind corrected is now --corrected-labels"):
        assert _groundtruth(["--intrinsics", "estimate", "--label-kind", "corrected"]) == CORRECTED
    with pytest.warns(DeprecationWarning, match="--label-kind"):
        assert _groundtruth(["--label-kind", "paper"]) == GroundTruthConfig()


def _sample_changes(args: list[str]) -> dict[str, object]:
    parser = argparse.ArgumentParser()
    add_sample_options(parser)
    return sample_changes(parser.parse_args(args))


def test_baselines_old_sample_options_warn_and_map() -> None:
    assert _sample_changes(["--label", "per_window", "--input-samples", "5"]) == {
        "label": "per_window",
        "input_samples": 5,
    }
    with pytest.warns(DeprecationWarning, match="--label denoised_track"):
        assert _sample_changes(["--label", "denoised"]) == {"label": "denoised_track"}
    with pytest.warns(DeprecationWarning, match="--window is now --input-samples"):
        assert _sample_changes(["--window", "5"]) == {"input_samples": 5}
