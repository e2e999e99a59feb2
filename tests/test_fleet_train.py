"""``sideslip train --stream``: training on rows streamed from Parquet, drive by drive."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from tests.conftest import turning_recording

from sideslip.cli import main
from sideslip.commands import train, train_fleet
from sideslip.commands.common import read_logs
from sideslip.errors import ConfigError, ReaderError
from sideslip.io import write_canonical
from sideslip.observers import load_observer, make_observer
from sideslip.training.stream import RowFiles, RunningMoments, write_rows


def _fleet(folder: Path, n: int = 10, samples: int = 9000) -> Path:
    """``n`` drives of ``samples`` samples (enough for a validation part of > 5000 samples)."""
    for i in range(n):
        write_canonical(turning_recording(n=samples, seed=i, name=f"d{i}", v_mps=8 + i,
                                          amplitude_rad=0.02 + 0.004 * i),
                        folder / f"d{i}.parquet")
    return folder


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    return _fleet(tmp_path_factory.mktemp("fleet") / "logs")


@pytest.fixture(scope="module")
def in_memory(fleet, tmp_path_factory):
    out = tmp_path_factory.mktemp("mem") / "mem.sideslip"
    train(fleet, observer_name="hybrid-mlp", out_path=out, preset="quick")
    return load_observer(out)


def _betas(model, folder: Path) -> np.ndarray:
    return np.concatenate([model.estimate(r).beta_rad for r in read_logs(folder, None, None)])


def test_moments_merged_part_by_part_equal_one_pass():
    rng = np.random.default_rng(3)
    x = rng.normal(5.0, 2.0, size=(10_001, 4)) * [1, 10, 0.1, 1e3]
    m = RunningMoments.of(np.empty((0, 4)))
    for part in np.array_split(x, [7, 100, 5000, 9999]):
        m = m.merge(RunningMoments.of(part))
    assert m.n == x.shape[0]
    np.testing.assert_allclose(m.mean, x.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(m.std, x.std(axis=0), rtol=1e-12)
    np.testing.assert_array_equal(m.lo, x.min(axis=0))
    np.testing.assert_array_equal(m.hi, x.max(axis=0))


def test_a_small_buffer_visits_every_row_once_per_epoch_in_a_new_order(tmp_path):
    rows = np.arange(300_000, dtype=np.float64)
    for i, part in enumerate(np.array_split(rows, 3)):  # 2 row groups per file
        write_rows(tmp_path / f"{i}.parquet", np.column_stack([part, -part]), part)
    files = RowFiles(tuple(sorted(tmp_path.glob("*.parquet"))), buffer_rows=100_000)
    assert len(files) == rows.size and files.n_columns == 2

    def ident(x, y):
        return x[:, :1].astype(np.float32), x[:, 1].astype(np.float32), y.astype(np.float32)

    src = files.stream(ident)
    rng = np.random.default_rng(0)
    epochs = []
    for _ in range(2):
        chunks = list(src.epoch(rng))
        assert all(c[0].shape[0] >= 100_000 for c in chunks[:-1])
        seen = np.concatenate([c[0][:, 0] for c in chunks])
        np.testing.assert_array_equal(np.sort(seen), rows)  # every row once …
        np.testing.assert_array_equal(np.concatenate([c[1] for c in chunks]), -seen)  # rows whole
        epochs.append(seen)
    assert not np.array_equal(epochs[0], epochs[1])  # … in another order each epoch
    assert np.mean(np.abs(np.diff(epochs[0]))) > 10_000  # and mixed, not in stored order
    mx, my = files.moments()
    np.testing.assert_allclose(mx.mean, [rows.mean(), -rows.mean()], rtol=1e-14)
    np.testing.assert_allclose(my.std, rows.std(), rtol=1e-12)


def test_streamed_training_equals_in_memory_where_the_rows_fit_one_buffer(fleet, in_memory,
                                                                          tmp_path):
    out = tmp_path / "stream.sideslip"
    done = train_fleet([fleet], observer_name="hybrid-mlp", out_path=out, preset="quick",
                       work_dir=tmp_path / "rows")
    streamed = load_observer(done.path)
    np.testing.assert_array_equal(_betas(streamed, fleet), _betas(in_memory, fleet))
    # the same σ model: one calibration (observers.uncertainty.SIGMA_CALIBRATION) on the same
    # validation residuals, gathered drive by drive or held in memory; only the words differ
    sigma, mem_sigma = streamed.sigma_model.to_dict(), in_memory.sigma_model.to_dict()
    assert sigma.pop("calibrated_on") == "validation recordings (read drive by drive)"
    assert mem_sigma.pop("calibrated_on") == "validation recordings"
    assert sigma == mem_sigma
    info, mem_info = streamed.training_info, in_memory.training_info
    assert info["split"] == mem_info["split"]
    for k in ("train", "validation", "test", "guard"):
        assert info["counts"][k] == mem_info["counts"][k], k
    assert not list((tmp_path / "rows").iterdir())  # the rows are removed after training


def test_a_smaller_buffer_trains_a_close_model_and_the_test_blocks_are_never_used(
        fleet, in_memory, tmp_path):
    a = train_fleet([fleet], observer_name="hybrid-mlp", out_path=tmp_path / "a.sideslip",
                    preset="quick", buffer_rows=20_000)
    # the same fleet with every test-block reference replaced: nothing trained may change
    split = load_observer(a.path).training_info["split"]
    from sideslip.evaluation.split import TEST, SplitConfig, split_recordings

    recs = read_logs(fleet, None, None)
    sp = split_recordings(recs, SplitConfig.from_dict(split))
    changed = tmp_path / "changed"
    for rs in sp.recordings:
        beta = np.where(rs.part == TEST, 0.3, rs.recording["beta_ref_rad"])
        write_canonical(rs.recording.with_channels(beta_ref_rad=beta),
                        changed / f"{rs.recording.meta.name}.parquet")
    b = train_fleet([changed], observer_name="hybrid-mlp", out_path=tmp_path / "b.sideslip",
                    preset="quick", buffer_rows=20_000)
    ma, mb = load_observer(a.path), load_observer(b.path)
    np.testing.assert_array_equal(_betas(ma, fleet), _betas(mb, fleet))
    assert ma.sigma_model.to_dict() == mb.sigma_model.to_dict()
    # another shuffle than in memory (another model), which learned what the in-memory one
    # learned: the speed-dependent term the kinematic model misses (conftest's truth)
    ref = np.concatenate([r["beta_ref_rad"] for r in recs])
    kin = np.concatenate([make_observer("kinematic", ma.vehicle).estimate(r).beta_rad
                          for r in recs])
    assert not np.array_equal(_betas(ma, fleet), _betas(in_memory, fleet))
    for model in (ma, in_memory):
        assert np.mean(np.abs(_betas(model, fleet) - ref)) < 0.1 * np.mean(np.abs(kin - ref))


def test_workers_give_the_in_process_model(fleet, in_memory, tmp_path):
    pytest.importorskip("dask.distributed", reason="the fleet extra (dask) is not installed")
    out = CliRunner().invoke(main, ["train", "--observer", "hybrid-mlp", "--train-preset", "quick",
                                    str(fleet), "--out", str(tmp_path / "w.sideslip"),
                                    "--workers", "2"])
    assert out.exit_code == 0, out.output
    np.testing.assert_array_equal(_betas(load_observer(tmp_path / "w.sideslip"), fleet),
                                  _betas(in_memory, fleet))


def test_bad_drives_and_sequence_observers_are_refused_with_the_reason(fleet, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    for p in sorted(fleet.glob("*.parquet"))[:2]:
        (logs / p.name).write_bytes(p.read_bytes())
    (logs / "broken.parquet").write_bytes(b"PAR1 not a parquet file")
    with pytest.raises(ReaderError, match=r"broken\.parquet.*survey|survey.*broken\.parquet"):
        train_fleet([logs], observer_name="hybrid-mlp", out_path=tmp_path / "x.sideslip",
                    preset="quick")
    with pytest.raises(ConfigError, match="does not train on a stream"):
        train_fleet([fleet], observer_name="hybrid-tcn", out_path=tmp_path / "t.sideslip",
                    preset="quick")
    few = tmp_path / "few"
    _fleet(few, n=2, samples=3000)
    with pytest.raises(ConfigError, match="validation part has .* samples"):
        train_fleet([few], observer_name="hybrid-mlp", out_path=tmp_path / "f.sideslip",
                    preset="quick")
    assert not (tmp_path / "f.sideslip").exists()


@pytest.mark.slow
def test_a_cluster_started_with_dasks_own_commands_gives_the_in_process_model(
        fleet, in_memory, tmp_path, dask_scheduler):
    done = train_fleet([fleet], observer_name="hybrid-mlp", out_path=tmp_path / "s.sideslip",
                       preset="quick", scheduler=dask_scheduler)
    np.testing.assert_array_equal(_betas(load_observer(done.path), fleet),
                                  _betas(in_memory, fleet))


@pytest.mark.slow
def test_the_gru_streamed_in_whole_sequences_equals_its_in_memory_training(fleet, tmp_path):
    train(fleet, observer_name="hybrid-gru", out_path=tmp_path / "mem.sideslip",
          preset="quick")
    one = train_fleet([fleet], observer_name="hybrid-gru", out_path=tmp_path / "s.sideslip",
                      preset="quick")
    mem, streamed = load_observer(tmp_path / "mem.sideslip"), load_observer(one.path)
    np.testing.assert_array_equal(_betas(streamed, fleet), _betas(mem, fleet))
    assert streamed.sigma_model.to_dict()["scale"] == mem.sigma_model.to_dict()["scale"]
    # buffers of about two drives: other chunks each epoch, a model that still learned
    small = load_observer(train_fleet([fleet], observer_name="hybrid-gru", preset="quick",
                                      out_path=tmp_path / "b.sideslip",
                                      buffer_rows=12_000).path)
    recs = read_logs(fleet, None, None)
    ref = np.concatenate([r["beta_ref_rad"] for r in recs])
    kin = np.concatenate([make_observer("kinematic", mem.vehicle).estimate(r).beta_rad
                          for r in recs])
    assert not np.array_equal(_betas(small, fleet), _betas(mem, fleet))
    assert np.mean(np.abs(_betas(small, fleet) - ref)) < 0.5 * np.mean(np.abs(kin - ref))
