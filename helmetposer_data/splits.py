"""Train/val/test protocols over the 30 HelmetPoser sequences.

A :class:`Protocol` names the sequences of each split and the IMU each split uses.
Presets follow the paper:

- ``"paper"``: train on every subject but D; validation = test = D's three sequences
  (``D_w``, ``D_r``, ``D_c``, the paper's D1-D3). Livox IMU throughout.
- ``"cross_motion:w"`` (also ``:r``, ``:c`` or a motion name): train on one motion of every
  subject but D; validation = test = D's sequences of the two other motions (the paper's
  "validation sets of the other two motion styles"). ``"cross_motion:w:all"`` uses every
  subject instead: train on all walks, test on all runs and stair climbs.
- ``"cross_imu"``: the paper split, trained on the Livox IMU and tested on the VectorNav.
  ``"cross_imu:vectornav"`` trains on the VectorNav and tests on the Livox.
- ``"loso:X"``: leave subject ``X`` out; validation = test = X's three sequences.

Plain lists work too: :meth:`Protocol.from_lists`, a mapping such as
``{"train": ["A_w"], "test": ["D_w"]}`` or the string ``"train=A_w,B_w;test=D_w"``.

Example:
    >>> from helmetposer_data import splits
    >>> splits.get_protocol("paper").test
    ('D_w', 'D_r', 'D_c')
    >>> splits.get_protocol("cross_imu").imu_for("test")
    'vectornav'
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from helmetposer_data import registry

__all__ = [
    "SPLITS",
    "Protocol",
    "SplitError",
    "available_protocols",
    "cross_imu",
    "cross_motion",
    "get_protocol",
    "loso",
    "loso_folds",
    "paper",
]

#: The split names every protocol has.
SPLITS = ("train", "val", "test")

#: The paper holds subject D out (test sets D1-D3 are D_w, D_r, D_c).
PAPER_TEST_SUBJECT = "D"


class SplitError(ValueError):
    """An unknown protocol or split name, or a protocol whose splits overlap."""


@dataclass(frozen=True)
class Protocol:
    """Sequence ids of each split and the IMU each split reads.

    Attributes:
        name: Protocol name (``"paper"``, ``"loso:A"``, ...).
        train: Training sequence ids, registry order.
        val: Validation sequence ids.
        test: Test sequence ids (may equal ``val``, as in the paper).
        train_imu: IMU name of the training split.
        val_imu: IMU name of the validation split.
        test_imu: IMU name of the test split.
    """

    name: str
    train: tuple[str, ...]
    val: tuple[str, ...]
    test: tuple[str, ...]
    train_imu: str = "livox"
    val_imu: str = "livox"
    test_imu: str = "livox"

    def __post_init__(self) -> None:
        for split in SPLITS:
            ids = _canonical_ids(getattr(self, split), self.name, split)
            object.__setattr__(self, split, ids)
            imu = _canonical_imu(getattr(self, f"{split}_imu"), self.name, split)
            object.__setattr__(self, f"{split}_imu", imu)
        if not self.train and not self.test and not self.val:
            raise SplitError(f"protocol {self.name!r} has no sequences in any split")
        for other in ("val", "test"):
            shared = sorted(set(self.train) & set(getattr(self, other)))
            if shared:
                raise SplitError(
                    f"protocol {self.name!r}: sequences {shared} are in both 'train' and "
                    f"{other!r}; a sequence may be in train or in val/test, not both"
                )

    def sequences(self, split: str) -> tuple[str, ...]:
        """Sequence ids of ``split`` (``"train"``, ``"val"`` or ``"test"``).

        Raises:
            SplitError: ``split`` is not a split name.
        """
        return getattr(self, parse_split(split))

    def imu_for(self, split: str) -> str:
        """IMU name (``"livox"`` / ``"vectornav"``) that ``split`` reads."""
        return getattr(self, f"{parse_split(split)}_imu")

    @property
    def all_sequences(self) -> tuple[str, ...]:
        """Union of the three splits, registry order."""
        used = set(self.train) | set(self.val) | set(self.test)
        return tuple(s for s in registry.SEQUENCES if s in used)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_dict` inverts it."""
        out: dict[str, Any] = {"name": self.name}
        for split in SPLITS:
            out[split] = list(getattr(self, split))
            out[f"{split}_imu"] = getattr(self, f"{split}_imu")
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Protocol:
        """Build a protocol from :meth:`to_dict` output (``*_imu`` keys optional)."""
        unknown = set(data) - {"name", "imu", *SPLITS, *(f"{s}_imu" for s in SPLITS)}
        if unknown:
            raise SplitError(
                f"protocol mapping has unknown keys {sorted(unknown)}; use "
                "'train', 'val', 'test', their '*_imu' and 'name'"
            )
        default_imu = data.get("imu", "livox")
        return cls(
            name=str(data.get("name", "custom")),
            train=tuple(_as_list(data.get("train"))),
            val=tuple(_as_list(data.get("val"))),
            test=tuple(_as_list(data.get("test"))),
            train_imu=data.get("train_imu", default_imu),
            val_imu=data.get("val_imu", default_imu),
            test_imu=data.get("test_imu", default_imu),
        )

    @classmethod
    def from_lists(
        cls,
        train: Iterable[str] | str = (),
        val: Iterable[str] | str = (),
        test: Iterable[str] | str = (),
        *,
        imu: str = "livox",
        name: str = "custom",
    ) -> Protocol:
        """A protocol from plain lists of sequence ids (strings may be comma separated).

        When ``val`` is empty it is set to ``test`` (the paper validates on its test set).
        """
        test_ids = tuple(_as_list(test))
        val_ids = tuple(_as_list(val)) or test_ids
        return cls(name, tuple(_as_list(train)), val_ids, test_ids, imu, imu, imu)


def parse_split(split: str) -> str:
    """Return ``split`` lower-cased after checking it is ``train``, ``val`` or ``test``.

    Raises:
        SplitError: Any other value.
    """
    key = str(split).strip().lower()
    aliases = {"validation": "val", "valid": "val", "training": "train", "testing": "test"}
    key = aliases.get(key, key)
    if key not in SPLITS:
        raise SplitError(f"no split {split!r}; splits are 'train', 'val' and 'test'")
    return key


def _as_list(value: Iterable[str] | str | None) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [v for v in value.replace(" ", "").split(",") if v]
    return [str(v) for v in value]


def _canonical_ids(ids: Iterable[str], name: str, split: str) -> tuple[str, ...]:
    try:
        wanted = {registry.parse_sequence(s).id for s in ids}
    except registry.RegistryError as exc:
        raise SplitError(f"protocol {name!r}, split {split!r}: {exc}") from None
    return tuple(s for s in registry.SEQUENCES if s in wanted)


def _canonical_imu(imu: str, name: str, split: str) -> str:
    try:
        return registry.parse_imu(imu).name
    except registry.RegistryError as exc:
        raise SplitError(f"protocol {name!r}, split {split!r}: {exc}") from None


def _ids(subjects: Iterable[str] | None = None, motions: Iterable[str] | None = None) -> list[str]:
    return [s.id for s in registry.select_sequences(subjects=subjects, motions=motions)]


def _other_subjects(held_out: Iterable[str]) -> list[str]:
    out = {registry.parse_subject(s).id for s in held_out}
    return [s for s in registry.SUBJECTS if s not in out]


def paper() -> Protocol:
    """The paper's protocol: train on A-C, E-J; validate and test on D_w, D_r, D_c."""
    test = _ids(subjects=[PAPER_TEST_SUBJECT])
    return Protocol(
        "paper", tuple(_ids(_other_subjects([PAPER_TEST_SUBJECT]))), tuple(test), tuple(test)
    )


def cross_motion(motion: str, *, test_subjects: Iterable[str] | str | None = "D") -> Protocol:
    """Train on one motion, test on the other two (paper Tables 8-9).

    Args:
        motion: The training motion (``w``/``r``/``c`` or ``walk``/``run``/``stairs``).
        test_subjects: Subjects held out for val/test (default D, as in the paper); the other
            subjects' sequences of ``motion`` form the training split. ``None`` uses every
            subject on both sides (train on everyone's ``motion``, test on everyone's others).

    Raises:
        SplitError: Unknown motion or subject.
    """
    try:
        train_motion = registry.parse_motion(motion)
        held = None if test_subjects is None else _as_list(test_subjects)
        others = [m for m in registry.MOTIONS if m != train_motion.id]
        if held is None:
            train = _ids(motions=[train_motion.id])
            test = _ids(motions=others)
            suffix = ":all"
        else:
            train = _ids(subjects=_other_subjects(held), motions=[train_motion.id])
            test = _ids(subjects=held, motions=others)
            suffix = (
                ""
                if {registry.parse_subject(s).id for s in held} == {"D"}
                else (":" + ",".join(registry.parse_subject(s).id for s in held))
            )
    except registry.RegistryError as exc:
        raise SplitError(f"cross_motion: {exc}") from None
    return Protocol(
        f"cross_motion:{train_motion.id}{suffix}", tuple(train), tuple(test), tuple(test)
    )


def cross_imu(train_imu: str = "livox", test_imu: str | None = None) -> Protocol:
    """The paper split trained on one IMU and validated/tested on the other (paper Table 10-11).

    Args:
        train_imu: IMU of the training split.
        test_imu: IMU of val/test; default: the other IMU.
    """
    try:
        train = registry.parse_imu(train_imu).name
        test = (
            registry.parse_imu(test_imu).name
            if test_imu
            else next(i for i in registry.IMUS if i != train)
        )
    except registry.RegistryError as exc:
        raise SplitError(f"cross_imu: {exc}") from None
    base = paper()
    name = "cross_imu" if train == "livox" and test == "vectornav" else f"cross_imu:{train}"
    return Protocol(name, base.train, base.val, base.test, train, test, test)


def loso(subject: str) -> Protocol:
    """Leave one subject out: train on the other nine, validate and test on ``subject``."""
    try:
        held = registry.parse_subject(subject).id
    except registry.RegistryError as exc:
        raise SplitError(f"loso: {exc}") from None
    test = tuple(_ids(subjects=[held]))
    return Protocol(f"loso:{held}", tuple(_ids(_other_subjects([held]))), test, test)


def loso_folds() -> list[Protocol]:
    """The ten leave-one-subject-out protocols, A to J."""
    return [loso(s) for s in registry.SUBJECTS]


def available_protocols() -> list[str]:
    """Every preset name :func:`get_protocol` accepts (besides custom lists)."""
    names = ["paper", "cross_imu", "cross_imu:vectornav"]
    names += [f"cross_motion:{m}" for m in registry.MOTIONS]
    names += [f"cross_motion:{m}:all" for m in registry.MOTIONS]
    names += [f"loso:{s}" for s in registry.SUBJECTS]
    return names


def _parse_list_spec(spec: str) -> Protocol:
    parts: dict[str, str] = {}
    for chunk in spec.split(";"):
        key, sep, value = chunk.partition("=")
        if not sep:
            raise SplitError(
                f"protocol {spec!r}: {chunk!r} is not 'split=ids'; write e.g. "
                "'train=A_w,B_w;test=D_w' (optional 'val=' and 'imu=')"
            )
        parts[key.strip().lower()] = value.strip()
    parts.setdefault("val", parts.get("test", ""))
    return Protocol.from_dict({"name": "custom", **parts})


def get_protocol(spec: str | Protocol | Mapping[str, Any] | None = None) -> Protocol:
    """Resolve a protocol preset name, mapping or list string (``None`` means ``"paper"``).

    Raises:
        SplitError: The name is not a preset (the message lists them), or the splits overlap.
    """
    if spec is None:
        return paper()
    if isinstance(spec, Protocol):
        return spec
    if isinstance(spec, Mapping):
        return Protocol.from_dict(spec)
    text = str(spec).strip()
    if "=" in text:
        return _parse_list_spec(text)
    head, _, rest = text.lower().partition(":")
    if head == "paper" and not rest:
        return paper()
    if head == "cross_imu":
        return cross_imu(rest or "livox")
    if head == "cross_motion" and rest:
        motion, _, subjects = rest.partition(":")
        if subjects == "all":
            return cross_motion(motion, test_subjects=None)
        return cross_motion(motion, test_subjects=subjects.upper() or "D")
    if head == "loso" and rest:
        return loso(rest)
    raise SplitError(
        f"no protocol {spec!r}; presets are {', '.join(available_protocols())}, "
        "or give lists such as 'train=A_w,B_w;test=D_w'"
    )
