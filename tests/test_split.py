import numpy as np
import pytest
from tests.conftest import turning_recording

from sideslip.errors import ConfigError
from sideslip.evaluation import GUARD, TEST, TRAIN, VALIDATION, SplitConfig, split_recordings
from sideslip.units import G_MPS2


def _dataset():
    # 10 gentle and 10 hard 60 s drives: each 2 blocks of 30 s
    gentle = [turning_recording(n=3000, v_mps=10.0, amplitude_rad=0.02, seed=i,
                                name=f"g{i}") for i in range(10)]
    hard = [turning_recording(n=3000, v_mps=20.0, amplitude_rad=0.06, seed=i, name=f"h{i}")
            for i in range(10)]
    return gentle + hard


def test_blocks_never_in_two_parts_and_guards_at_changes():
    sp = split_recordings(_dataset(), SplitConfig(guard_s=1.0))
    for rs in sp.recordings:
        for b in np.unique(rs.block):
            parts = set(np.unique(rs.part[rs.block == b])) - {GUARD}
            assert len(parts) == 1, f"block {b} of {rs.recording.meta.name} in parts {parts}"
        change = np.flatnonzero(np.diff(rs.block_part[rs.block]) != 0)
        for c in change:  # 50 guard samples each side of a part change
            assert np.all(rs.part[c - 49:c + 51] == GUARD)


def test_both_parts_have_high_ay_blocks_and_fractions():
    sp = split_recordings(_dataset())
    bc = sp.block_counts()
    assert bc["test"]["high"] >= 1 and bc["test"]["low"] >= 1
    assert bc["train"]["high"] >= 1 and bc["train"]["low"] >= 1
    assert bc["test"]["high"] == 4 and bc["test"]["low"] == 4  # 20 % of 20 blocks per stratum
    ay_test = max(rs.block_max_ay_mps2[rs.block_part == TEST].max(initial=0)
                  for rs in sp.recordings)
    assert ay_test > 0.5 * G_MPS2


def test_deterministic_by_seed_and_seed_matters():
    a = split_recordings(_dataset(), SplitConfig(seed=3))
    b = split_recordings(_dataset(), SplitConfig(seed=3))
    c = split_recordings(_dataset(), SplitConfig(seed=4))
    pa = np.concatenate([r.part for r in a.recordings])
    assert np.array_equal(pa, np.concatenate([r.part for r in b.recordings]))
    assert not np.array_equal(pa, np.concatenate([r.part for r in c.recordings]))


def test_pieces_are_contiguous_and_disjoint():
    sp = split_recordings(_dataset())
    train_t = {(p.meta.name.split("[")[0], t) for p in sp.train for t in p.t_s}
    test_t = {(p.meta.name.split("[")[0], t) for p in sp.test for t in p.t_s}
    val_t = {(p.meta.name.split("[")[0], t) for p in sp.validation for t in p.t_s}
    assert not train_t & test_t and not val_t & test_t and not train_t & val_t
    for p in sp.train:
        assert np.allclose(np.diff(p.t_s), 0.02)
    counts = sp.counts()
    assert counts["validation"] > 0 and counts["test"] > 0 and counts["train"] > counts["test"]
    assert TRAIN == 0 and VALIDATION == 2


def test_split_by_files():
    sp = split_recordings(_dataset(), SplitConfig(method="files"))
    for rs in sp.recordings:
        assert len(set(rs.part.tolist())) == 1
    assert sum(rs.part[0] == TEST for rs in sp.recordings) == 4


def test_bad_config():
    with pytest.raises(ValueError, match="test_fraction"):
        SplitConfig(test_fraction=1.5)


def test_a_drive_split_with_the_parts_of_a_first_pass_and_a_changed_drive_refused():
    from sideslip.errors import ReaderError
    from sideslip.evaluation.split import assign_blocks, block_layout, split_assigned

    recs = [turning_recording(n=6000, seed=s, name=f"r{s}") for s in range(3)]
    cfg = SplitConfig(block_s=10.0, seed=2)
    parts = assign_blocks([block_layout(r, cfg)[1] for r in recs], cfg)
    whole = split_recordings(recs, cfg)
    for rs, r, bp in zip(whole.recordings, recs, parts, strict=True):  # drive by drive …
        (one,) = split_assigned([r], [bp], cfg, source="drive")
        np.testing.assert_array_equal(one.part, rs.part)  # … gives the split of all at once
    with pytest.raises(ReaderError, match="drive: 1 recording"):
        split_assigned(recs[:1], parts[:2], cfg, source="drive")
    with pytest.raises(ReaderError, match="blocks now"):
        split_assigned([recs[0].slice(0, 3000)], parts[:1], cfg, source="drive")


def test_held_out_drives_are_whole_disjoint_and_stratified():
    from sideslip.evaluation.split import held_out_drives

    recs = [turning_recording(n=800, seed=s, name=f"d{s}",
                              amplitude_rad=0.02 if s % 2 else 0.12) for s in range(10)]
    train, held = held_out_drives(recs, SplitConfig(seed=3))
    names = [r.meta.name for r in held]
    assert len(held) == 2 and not set(names) & {r.meta.name for r in train}
    assert all(r is recs[int(n[1:])] for r, n in zip(held, names, strict=True))  # whole
    assert len(train) + len(held) == len(recs)
    # one held-out drive from each |ay| stratum (gentle: odd seeds, harsh: even seeds)
    assert sorted(int(n[1:]) % 2 for n in names) == [0, 1]
    assert held_out_drives(recs, SplitConfig(seed=3))[1] == held  # seeded
    with pytest.raises(ConfigError, match="at least 2"):
        held_out_drives(recs[:1])
