"""The deterministic train/validation/test split: contiguous blocks, never random samples.

Neighbouring samples at 50 Hz are nearly equal, so a random per-sample split leaks the test set
into training. Here each recording is cut into contiguous blocks (default 30 s; or each whole
file is one block); blocks are stratified by whether their |ay| exceeds 0.5 g, and within each
stratum a seeded permutation assigns ``test_fraction`` of them to the test part and
``validation_fraction`` of the rest to validation. Samples within ``guard_s`` of a boundary
between blocks of different parts are dropped from both ("guard"), so that no test sample has a
training sample a few milliseconds away.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, ReaderError
from ..signals.derived import MIN_SPEED_MPS, lateral_basis, smoothed_abs_ay, usable_reference
from ..signals.recording import Recording
from ..signals.validation import runs
from ..units import G_MPS2

TRAIN, TEST, VALIDATION, GUARD = 0, 1, 2, -1
PART_NAMES = {TRAIN: "train", TEST: "test", VALIDATION: "validation", GUARD: "guard"}

#: The paper's boundary between "normal" and "dynamic" driving (Section VI-B/C): 0.5 g.
DYNAMIC_AY_MPS2 = 0.5 * G_MPS2


@dataclass(frozen=True)
class SplitConfig:
    """How to split. The defaults are the protocol of every number this package reports."""

    method: Literal["blocks", "files"] = "blocks"
    block_s: float = 30.0
    guard_s: float = 1.0
    test_fraction: float = 0.2
    validation_fraction: float = 0.1
    seed: int = 0
    #: Stratification threshold on a block's max smoothed |ay|, m/s².
    stratify_ay_mps2: float = DYNAMIC_AY_MPS2

    def __post_init__(self) -> None:
        if self.method not in ("blocks", "files"):
            raise ConfigError(f"split method must be 'blocks' or 'files', got {self.method!r}")
        if not 0 <= self.test_fraction < 1 or not 0 <= self.validation_fraction < 1:
            raise ConfigError("test_fraction and validation_fraction must be in [0, 1) "
                              f"(got {self.test_fraction} and {self.validation_fraction})")
        if self.block_s <= 0 or self.guard_s < 0:
            raise ConfigError("block_s must be positive and guard_s non-negative")

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> SplitConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown split settings {sorted(unknown)}")
        return cls(**d)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class RecordingSplit:
    """Per-sample part labels (TRAIN/TEST/VALIDATION/GUARD) and block ids of one recording."""

    recording: Recording
    part: NDArray[np.int8]
    block: NDArray[np.int32]
    #: Per block: max smoothed |ay|, m/s².
    block_max_ay_mps2: NDArray[np.float64]
    block_part: NDArray[np.int8]

    def mask(self, part: int) -> NDArray[np.bool_]:
        return self.part == part

    def pieces(self, part: int) -> list[Recording]:
        """Contiguous runs of ``part`` as recordings (for training and validation)."""
        out = []
        for a, b in runs(self.part == part):
            if b - a >= 2:
                out.append(self.recording.slice(
                    a, b, name=f"{self.recording.meta.name}[{PART_NAMES[part]}@"
                    f"{self.recording.t_s[a]:.1f}s]"))
        return out


@dataclass(frozen=True, eq=False)
class DatasetSplit:
    config: SplitConfig
    recordings: list[RecordingSplit] = field(default_factory=list)

    def pieces(self, part: int) -> list[Recording]:
        return [p for rs in self.recordings for p in rs.pieces(part)]

    @property
    def train(self) -> list[Recording]:
        return self.pieces(TRAIN)

    @property
    def validation(self) -> list[Recording]:
        return self.pieces(VALIDATION)

    @property
    def test(self) -> list[Recording]:
        return self.pieces(TEST)

    def counts(self) -> dict[str, int]:
        out = {n: 0 for n in PART_NAMES.values()}
        for rs in self.recordings:
            for code, n in PART_NAMES.items():
                out[n] += int(np.sum(rs.part == code))
        return out

    def block_counts(self) -> dict[str, dict[str, int]]:
        """Blocks per part and stratum (``low``/``high`` |ay|)."""
        thr = self.config.stratify_ay_mps2
        out: dict[str, dict[str, int]] = {}
        for rs in self.recordings:
            for p, a in zip(rs.block_part, rs.block_max_ay_mps2, strict=True):
                d = out.setdefault(PART_NAMES[int(p)], {"low": 0, "high": 0})
                d["high" if a > thr else "low"] += 1
        return out


def _blocks(rec: Recording, cfg: SplitConfig) -> NDArray[np.int32]:
    n = len(rec)
    if cfg.method == "files":
        return np.zeros(n, dtype=np.int32)
    per = max(1, int(round(cfg.block_s * rec.meta.rate_hz)))
    block = np.arange(n, dtype=np.int64) // per
    # a short tail (< half a block) joins the previous block
    n_full = n // per
    if n_full >= 1 and n - n_full * per < per // 2:
        block[block == n_full] = n_full - 1
    return block.astype(np.int32)


def _block_max_ay(rec: Recording, block: NDArray[np.int32]) -> NDArray[np.float64]:
    """Per block id 0..max: the block's max smoothed |ay| (|v·r| without ay), m/s² (0
    without either: :func:`~sideslip.signals.derived.lateral_basis`)."""
    ay = smoothed_abs_ay(rec) if lateral_basis(rec) is not None else np.zeros(len(rec))
    nb = int(block.max()) + 1 if block.size else 0
    return np.array([float(np.nanmax(ay[block == j])) if np.any(block == j) else 0.0
                     for j in range(nb)], dtype=np.float64)


def _take(n: int, fraction: float) -> int:
    if n <= 1:
        return 0
    return int(min(n - 1, max(1, round(fraction * n))))


def block_layout(rec: Recording, config: SplitConfig | None = None
                 ) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
    """The blocks of one recording: the block id of each sample and each block's max smoothed
    |ay|, m/s² (what the stratified assignment reads; :func:`assign_blocks`)."""
    cfg = config or SplitConfig()
    block = _blocks(rec, cfg)
    return block, _block_max_ay(rec, block)


def assign_blocks(block_max_ay: Sequence[NDArray[np.float64]],
                  config: SplitConfig | None = None) -> list[NDArray[np.int8]]:
    """The part (TRAIN/TEST/VALIDATION) of every block of a data set, given each recording's
    block max |ay| in the data set's order (:func:`block_layout`): within each stratum (max
    |ay| above ``stratify_ay_mps2`` or not) a permutation seeded by ``seed`` over all blocks
    of all recordings takes ``test_fraction`` for test and ``validation_fraction`` of the rest
    for validation. Only the block maxima are needed, so a data set larger than memory is
    assigned from a first pass over its recordings."""
    cfg = config or SplitConfig()
    sizes = [int(np.size(a)) for a in block_max_ay]
    max_ay = (np.concatenate([np.asarray(a, dtype=np.float64) for a in block_max_ay])
              if sizes else np.empty(0))
    high = max_ay > cfg.stratify_ay_mps2
    rng = np.random.default_rng(cfg.seed)
    assign = np.full(max_ay.size, TRAIN, dtype=np.int8)
    for stratum in (False, True):
        idx = np.flatnonzero(high == stratum)
        if idx.size == 0:
            continue
        perm = idx[rng.permutation(idx.size)]
        n_test = _take(idx.size, cfg.test_fraction) if cfg.test_fraction > 0 else 0
        assign[perm[:n_test]] = TEST
        rest = perm[n_test:]
        n_val = _take(rest.size, cfg.validation_fraction) if cfg.validation_fraction > 0 else 0
        assign[rest[:n_val]] = VALIDATION
    return np.split(assign, np.cumsum(sizes)[:-1]) if sizes else []


def split_recording(rec: Recording, block: NDArray[np.int32],
                    block_max_ay: NDArray[np.float64], block_part: NDArray[np.int8],
                    config: SplitConfig | None = None) -> RecordingSplit:
    """The per-sample labels of one recording from its blocks (:func:`block_layout`) and
    their parts (:func:`assign_blocks`): each sample takes its block's part, and samples
    within ``guard_s`` of a change of part are GUARD."""
    cfg = config or SplitConfig()
    bpart = np.asarray(block_part, dtype=np.int8)
    part = bpart[block].astype(np.int8) if block.size else np.zeros(0, dtype=np.int8)
    g = int(round(cfg.guard_s * rec.meta.rate_hz))
    if g > 0 and part.size:
        change = np.flatnonzero(np.diff(part) != 0) + 1
        guard = np.zeros(part.size, dtype=bool)
        for c in change:
            guard[max(0, c - g):min(part.size, c + g)] = True
        part = np.where(guard, GUARD, part).astype(np.int8)
    return RecordingSplit(rec, part, block, np.asarray(block_max_ay, dtype=np.float64), bpart)


def split_assigned(recordings: Sequence[Recording], block_parts: Sequence[NDArray[np.int8]],
                   config: SplitConfig | None = None, *, source: str = "") -> list[RecordingSplit]:
    """The recordings of one drive split with the parts :func:`assign_blocks` gave their blocks
    from a first pass over a larger data set (one array per recording, in order);
    :class:`~sideslip.errors.ReaderError` naming ``source`` where the recordings or their
    blocks are no longer those of the first pass (the drive changed in between)."""
    cfg = config or SplitConfig()
    if len(recordings) != len(block_parts):
        raise ReaderError(f"{source}: {len(recordings)} recording(s) now, {len(block_parts)} "
                          "in the first pass (the drive changed in between)")
    out = []
    for r, bp in zip(recordings, block_parts, strict=True):
        block, bmax = block_layout(r, cfg)
        if bmax.size != np.size(bp):
            raise ReaderError(f"{source}: {r.meta.name} has {bmax.size} blocks now, "
                              f"{np.size(bp)} in the first pass (the drive changed in between)")
        out.append(split_recording(r, block, bmax, bp, cfg))
    return out


def split_recordings(recordings: Sequence[Recording],
                     config: SplitConfig | None = None) -> DatasetSplit:
    """Split recordings into train / validation / test by stratified contiguous blocks
    (``test_fraction=0``: train and validation only): :func:`block_layout` of each,
    :func:`assign_blocks` over all, :func:`split_recording` of each."""
    cfg = config or SplitConfig()
    if not recordings:
        raise ConfigError("nothing to split: no recordings")
    layouts = [block_layout(r, cfg) for r in recordings]
    parts = assign_blocks([bmax for _, bmax in layouts], cfg)
    return DatasetSplit(cfg, [split_recording(r, b, bmax, bp, cfg) for r, (b, bmax), bp
                              in zip(recordings, layouts, parts, strict=True)])


def training_split(recordings: Sequence[Recording],
                   config: SplitConfig | None = None) -> DatasetSplit:
    """Every block of ``recordings`` for training: train and a validation part carved from
    them (``config.validation_fraction`` of the blocks, stratified, guard bands between), no
    test part. For training on some drives and scoring others (:func:`scoring_split`)."""
    cfg = dataclasses.replace(config or SplitConfig(), test_fraction=0.0)
    return split_recordings(recordings, cfg)


def scoring_split(recordings: Sequence[Recording],
                  config: SplitConfig | None = None) -> DatasetSplit:
    """Every sample of ``recordings`` in the test part (no guard bands), cut into the blocks of
    ``config`` so that scenarios (normal/dynamic blocks) are scored as in the protocol. For
    data that no observer was fitted on."""
    cfg = config or SplitConfig()
    if not recordings:
        raise ConfigError("nothing to score: no recordings")
    out: list[RecordingSplit] = []
    for r in recordings:
        b, bmax = block_layout(r, cfg)
        nb = bmax.size
        out.append(RecordingSplit(r, np.full(len(r), TEST, dtype=np.int8), b, bmax,
                                  np.full(nb, TEST, dtype=np.int8)))
    return DatasetSplit(dataclasses.replace(cfg, guard_s=0.0), out)


def first_labelled(recordings: Sequence[Recording], seconds: float,
                   min_speed_mps: float = MIN_SPEED_MPS) -> list[Recording]:
    """The first ``seconds`` of labelled driving of ``recordings``: the recordings in their
    order, each from its start, until the samples with a usable reference
    (:func:`~sideslip.signals.derived.usable_reference`: finite, moving) add up to
    ``seconds`` (the last one cut there, named ``name[first N s]``); what a user with a
    borrowed reference sensor for ``seconds`` has. ConfigError where there is less."""
    if not seconds > 0:
        raise ConfigError(f"--labels must be a positive number of seconds, got {seconds}")
    out: list[Recording] = []
    left = float(seconds)
    for r in recordings:
        if "beta_ref_rad" not in r or len(r) < 2:
            continue
        dt = float(np.median(np.diff(r.t_s)))
        count = np.cumsum(usable_reference(r, min_speed_mps))  # labelled samples so far
        need = max(1, round(left / dt))
        if count[-1] <= need:
            out.append(r)
            left -= float(count[-1]) * dt
        else:
            stop = int(np.searchsorted(count, need, side="left")) + 1
            out.append(r.slice(0, stop, name=f"{r.meta.name}[first {seconds:g} s]"))
            left = 0.0
        if left < 0.5 * dt:  # within half a sample of the budget
            return out
    raise ConfigError(f"--labels {seconds:g} s: the training data hold only "
                      f"{seconds - left:.1f} s of labelled driving (a reference at ≥ "
                      f"{min_speed_mps:g} m/s); give at most that")


def held_out_drives(recordings: Sequence[Recording], config: SplitConfig | None = None
                    ) -> tuple[list[Recording], list[Recording]]:
    """(training drives, held-out drives): the recordings assigned whole, by the split of
    ``config`` with ``method="files"`` (each recording one block: ``test_fraction`` of them
    held out, stratified by their max |ay|, seeded), so that no held-out drive shares a
    sample, a driver's day or a sensor offset with training. ConfigError with fewer than two
    recordings or where no drive is held out."""
    cfg = dataclasses.replace(config or SplitConfig(), method="files")
    if len(recordings) < 2:
        raise ConfigError(f"holding out whole drives needs at least 2 recordings, got "
                          f"{len(recordings)}")
    sp = split_recordings(recordings, cfg)
    held = [rs.recording for rs in sp.recordings if np.all(rs.block_part == TEST)]
    train = [rs.recording for rs in sp.recordings if not np.all(rs.block_part == TEST)]
    if not held or not train:
        raise ConfigError(f"the split by files held out {len(held)} of {len(recordings)} "
                          "recordings: need some on both sides")
    return train, held
