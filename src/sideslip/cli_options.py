"""The vocabulary of the ``sideslip`` command line: every option shared by several commands,
defined once (name, type, default, help with units), the deprecated spellings of one release,
``--quiet``, and the summary every command ends with.

One name, one meaning: ``--train-preset`` is a training preset of the learned observers and
``--data-preset`` a preset of the simulated data set; ``--split-seed`` seeds the train/test
split, ``--data-seed`` the simulated data set, ``--train-seed`` the training of one model, and
``--n-seeds`` counts training seeds. ``tests/test_cli_vocabulary.py`` holds every command to it.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

import click
from click import _textwrap

from .evaluation.seeds import BENCHMARK_SEEDS
from .observers import observer_help, observer_names, training_presets
from .progress import set_quiet
from .signals.derived import MIN_SPEED_MPS
from .sim.dataset import DATASET_PRESETS

F = Callable[..., Any]


class _HelpWrapper(_textwrap.TextWrapper):
    """click's help wrapper, breaking lines at spaces only: never inside an option or channel
    name (``--data-|preset``, ``speed_mp|s``)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **{**kwargs, "break_on_hyphens": False,
                                   "break_long_words": False})


# click's wrap_text imports it from click._textwrap at each call
_textwrap.TextWrapper = _HelpWrapper  # type: ignore[misc]

#: The release that drops the deprecated spellings.
DROPPED_IN = "0.2"


class Command(click.Command):
    """A command that accepts the old spellings of its options (``renamed``: old -> new) for
    one release: each is rewritten to its new name with a warning on stderr, so that the
    run is the run of the new spelling. An old name that became two options (``--seed`` of
    ``benchmark``) maps to a tuple of new names, all given the value."""

    renamed: dict[str, str | tuple[str, ...]] = {}

    def __init__(self, *args: Any, renamed: dict[str, str | tuple[str, ...]] | None = None,
                 **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.renamed = dict(renamed or {})
        if self.renamed:
            old = "\n".join(f"  {o} -> {n if isinstance(n, str) else ' and '.join(n)}"
                             for o, n in self.renamed.items())
            self.epilog = ((self.epilog or "") + f"\b\nRenamed options (the old spelling is "
                           f"accepted until sideslip {DROPPED_IN},\nwith a warning):\n{old}")

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        return super().parse_args(ctx, self._rewrite(args))

    def _rewrite(self, args: list[str]) -> list[str]:
        out: list[str] = []
        for i, a in enumerate(args):
            if a == "--":
                return out + args[i:]
            name, eq, value = a.partition("=")
            new = self.renamed.get(name)
            if new is None:
                out.append(a)
                continue
            news = (new,) if isinstance(new, str) else new
            click.echo(f"warning: {name} is deprecated in `sideslip {self.name}`: use "
                       f"{' and '.join(news)} (the old spelling goes in sideslip "
                       f"{DROPPED_IN})", err=True)
            if eq:
                out += [f"{n}={value}" for n in news]
            elif len(news) == 1:
                out.append(news[0])
            else:  # one value for several options: repeat it after each
                nxt = args[i + 1] if i + 1 < len(args) else ""
                out.append(news[0])
                for n in news[1:]:
                    out += [nxt, n]
        return out


def command(name: str | None = None, *, renamed: dict[str, str | tuple[str, ...]] | None = None
            ) -> Callable[[F], Command]:
    """A :class:`Command` with ``--quiet`` and the ``renamed`` options (old -> new)."""
    def make(f: F) -> Command:
        cmd = click.command(name, cls=Command, renamed=renamed)(quiet_option(f))
        assert isinstance(cmd, Command)
        return cmd
    return make


# ------------------------------------------------------------------------------- output
class Console:
    """Where a command's lines go: the summary on stdout, progress notes on stderr (none
    with ``--quiet``)."""

    quiet = False


def _set_quiet(ctx: click.Context, param: click.Parameter, value: bool) -> bool:
    Console.quiet = value
    set_quiet(value)
    return value


def quiet_option(f: F) -> F:
    return click.option("--quiet", "-q", is_flag=True, default=False, expose_value=False,
                        callback=_set_quiet, is_eager=True,
                        help="Print only the closing summary and errors: no progress notes, "
                             "no progress bars (bars are shown only on a terminal anyway).")(f)


def note(message: str) -> None:
    """A progress note on stderr (dropped with ``--quiet``)."""
    if not Console.quiet:
        click.echo(message, err=True)


def summary(rows: Sequence[tuple[str, Any]], title: str | None = None) -> None:
    """The closing summary of a command: ``label  value`` rows, the values aligned; a value
    that is a list is one row per item under its label."""
    if title:
        click.echo(title)
    width = max((len(k) for k, _ in rows), default=0)
    for k, v in rows:
        items = v if isinstance(v, list | tuple) else [v]
        for j, item in enumerate(items or [""]):
            click.echo(f"  {(k if j == 0 else ''):<{width}}  {item}")


def echo_lines(lines: Sequence[str]) -> None:
    for line in lines:
        click.echo(line)


# ------------------------------------------------------------------------------- options
_MAPPING_HELP = ("Mapping TOML: the log's columns or signals as channels and units (needed "
                 "for CSV/Parquet/MAT/MDF4 not in the canonical layout, CAN logs with a DBC, "
                 "ROS 2 bags).")


def mapping_option(f: F) -> F:
    return click.option("--mapping", type=click.Path(exists=True), metavar="FILE.toml",
                        help=_MAPPING_HELP)(f)


def vehicle_option(f: F) -> F:
    return click.option("--vehicle", metavar="PRESET|FILE.toml",
                        help="Vehicle: a preset name or a vehicle TOML (default: the vehicle "
                             "the log names).")(f)


def observer_option(*, required: bool = False, default: str | None = None,
                    learned: bool | None = None, what: str = "") -> Callable[[F], F]:
    """``--observer``, its choices from the registry (``learned``: only learned / only
    physics ones)."""
    names = observer_names() if learned is None else observer_names(learned=learned)
    return click.option("--observer", "observer_name", required=required, default=default,
                        show_default=default is not None, type=click.Choice(names),
                        help="Observer (a registered name)" + (f": {what}" if what else "")
                        + f" ({observer_help(names)}).")


def observers_option(f: F) -> F:
    def check(ctx: click.Context, param: click.Parameter, value: str) -> str:
        known = observer_names()
        unknown = [n for n in names_of(value) or [] if n not in known]
        if unknown:
            raise click.BadParameter(f"unknown observer(s) {', '.join(unknown)}; the "
                                     f"registered ones are {', '.join(known)}")
        return value
    return click.option("--observers", default=",".join(observer_names()),
                        show_default="all of them", callback=check, metavar="NAME,NAME,…",
                        help="Comma-separated observers to run, of: "
                             + ", ".join(observer_names()) + ".")(f)


def model_option(*, required: bool = False) -> Callable[[F], F]:
    return click.option("--model", required=required, type=click.Path(exists=True),
                        metavar="FILE.sideslip",
                        help="A trained model artifact (written by sideslip train).")


def train_preset_option(f: F) -> F:
    return click.option("--train-preset", "preset", type=click.Choice(training_presets()),
                        default="paper", show_default=True,
                        help="Training preset of the learned observers (epochs, batch, "
                             "learning rate; quick: a short run for trying things out).")(f)


def data_preset_option(f: F) -> F:
    return click.option("--data-preset", "preset", type=click.Choice(list(DATASET_PRESETS)),
                        default="paper", show_default=True,
                        help="Preset of the simulated data set (paper: the paper's 1.03 M "
                             "samples, 5.7 h at 50 Hz; quick: 45 k samples).")(f)


def data_seed_option(f: F) -> F:
    return click.option("--data-seed", type=int, default=0, show_default=True,
                        help="Seed of the simulated data set (scenarios, road surfaces, "
                             "sensor noise).")(f)


def split_seed_option(f: F) -> F:
    return click.option("--split-seed", type=int, default=0, show_default=True,
                        help="Seed of the train/validation/test split.")(f)


def split_options(f: F) -> F:
    """``--split-by``, ``--block-s`` and ``--split-seed``: the evaluation protocol's split."""
    f = split_seed_option(f)
    f = click.option("--block-s", type=click.FloatRange(min=0, min_open=True), default=30.0,
                     show_default=True, metavar="SECONDS",
                     help="Length of the split's blocks, s (with --split-by blocks).")(f)
    return click.option("--split-by", type=click.Choice(["blocks", "files"]), default="blocks",
                        show_default=True,
                        help="blocks: train/test blocks of --block-s inside the drives (the "
                             "paper's 80/20 split); files: 20 % of the recordings held out "
                             "whole (unseen drives).")(f)


def min_speed_option(f: F) -> F:
    return click.option("--min-speed", type=click.FloatRange(min=0), default=MIN_SPEED_MPS,
                        show_default=True, metavar="M/S",
                        help="Samples below this speed, m/s, are not scored (β is "
                             "ill-defined near standstill).")(f)


def n_seeds_option(default: int | None) -> Callable[[F], F]:
    return click.option("--n-seeds", "n_seeds", type=click.IntRange(min=1), default=default,
                        show_default=default is not None,
                        help="Training seeds per learned observer: each is trained with the "
                             "seeds 0..N-1 (fixed before training), reported as the median "
                             "and range over them; physics observers run once"
                             + ("" if default is not None else
                                f" (default: {BENCHMARK_SEEDS} for --data-preset paper and "
                                "--data, 1 for quick)") + ".")


def json_option(f: F) -> F:
    return click.option("--json", "json_path", type=click.Path(), metavar="FILE.json",
                        help="Also write the full results as JSON to FILE (the console "
                             "shows the summary only).")(f)


def inputs_option(f: F) -> F:
    return click.option("--inputs", "inputs", metavar="CHANNEL,…",
                        help="Comma-separated input channels of learned observers, e.g. "
                             "'ay_mps2, yaw_rate_radps, speed_mps, steer_angle_rad' (default: "
                             "the paper's set where the log has it).")(f)


def train_data_options(f: F) -> F:
    """``--train`` and ``--train-mapping``."""
    f = click.option("--train-mapping", type=click.Path(exists=True), metavar="FILE.toml",
                     help="Mapping TOML for --train (default: --mapping).")(f)
    return click.option("--train", "train_path", type=click.Path(exists=True), metavar="PATH",
                        help="Fit on all of this log or folder (its validation part carved "
                             "from it) and score all of the data instead of its test "
                             "split.")(f)


def set_option(f: F) -> F:
    return click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
                        help="A constructor keyword of the observer on top of its preset "
                             "(repeatable; VALUE as JSON, else a string), e.g. --set "
                             "physics_core=ekf-dbm; an unknown KEY is refused with the known "
                             "ones.")(f)


def cluster_options(what: str) -> Callable[[F], F]:
    """``--workers`` and ``--scheduler`` of a fleet command; ``what`` runs there."""
    def add(f: F) -> F:
        f = click.option("--scheduler", default=None, metavar="tcp://HOST:PORT",
                         help=f"A running Dask cluster (dask scheduler / dask worker; the "
                              f"paths must be the same on its workers): {what} there.")(f)
        return click.option("--workers", type=click.IntRange(min=1), default=None,
                            metavar="N",
                            help=f"A local Dask cluster of N processes: {what} there.")(f)
    return add


def work_dir_option(what: str) -> Callable[[F], F]:
    return click.option("--work-dir", type=click.Path(), default=None, metavar="DIR",
                        help=f"Folder of intermediate files: {what} into a fresh folder "
                             "under DIR, removed at the end (default: under the cache; with "
                             "--scheduler a folder the workers share).")


def names_of(spec: str | None) -> list[str] | None:
    """``"a, b,c"`` -> ``["a", "b", "c"]``; None stays None."""
    return None if spec is None else [n.strip() for n in spec.split(",") if n.strip()]


def settings_of(pairs: tuple[str, ...]) -> dict[str, Any]:
    """``--set KEY=VALUE`` pairs as constructor keywords (VALUE parsed as JSON, else kept as
    the string)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, eq, value = pair.partition("=")
        if not eq or not key.strip():
            raise click.BadParameter(f"{pair!r} is not KEY=VALUE", param_hint="'--set'")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def exit_failed(lines: Sequence[str]) -> None:
    """Print ``lines`` on stderr and exit 1 (the run failed; 2 is for usage errors)."""
    for line in lines:
        click.echo(line, err=True)
    sys.exit(1)
