"""One vocabulary across the command line: every option has a help line, one name has one
meaning in every command, the old spellings still work (with a warning, to the same call),
and the exit status says what went wrong (1 a failed run, 2 a usage error)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import click
import pytest
from click.testing import CliRunner
from tests.conftest import turning_recording

import sideslip.commands as commands
from sideslip.cli import main
from sideslip.cli_options import Command
from sideslip.io import write_canonical
from sideslip.observers import observer_names

#: Names whose meaning is "what this command writes": their help says so first, then what.
PER_COMMAND = {"--out"}
#: Units a float option states (in its help or metavar).
UNIT = re.compile(r"\b(s|m/s|mrad|rad|SECONDS|M/S|BIT/S)\b|, s\b")


def _commands() -> dict[str, click.Command]:
    return dict(main.commands)


def _options(cmd: click.Command) -> list[click.Option]:
    return [p for p in cmd.params if isinstance(p, click.Option)]


def _meaning(opt: click.Option) -> str:
    """The option's meaning: its help up to the first ':' or sentence end."""
    return re.split(r":|\.(\s|$)", opt.help or "", maxsplit=1)[0].strip()


def test_every_option_has_help_and_floats_state_their_unit() -> None:
    missing, unitless = [], []
    for name, cmd in [("sideslip", main), *_commands().items()]:
        for opt in _options(cmd):
            if opt.hidden or "--help" in opt.opts:
                continue
            if not (opt.help or "").strip():
                missing.append(f"{name} {opt.opts[0]}")
            base = opt.type
            if isinstance(base, click.types.FloatParamType):
                if not UNIT.search(f"{opt.help} {opt.metavar or ''}"):
                    unitless.append(f"{name} {opt.opts[0]}")
    assert not missing, f"options without a help line: {missing}"
    assert not unitless, f"float options without a unit: {unitless}"


def test_one_name_one_meaning() -> None:
    seen: dict[str, list[tuple[str, click.Option]]] = {}
    for name, cmd in _commands().items():
        for opt in _options(cmd):
            for o in opt.opts + opt.secondary_opts:
                seen.setdefault(o, []).append((name, opt))
    # the ambiguous old names are not options of any command any more
    assert not {"--preset", "--seed", "--seeds"} & set(seen)
    clashes = []
    for o, uses in seen.items():
        kinds = {(type(opt.type).__name__, opt.is_flag, opt.multiple) for _, opt in uses}
        meanings = {_meaning(opt) for _, opt in uses}
        if o in PER_COMMAND:
            meanings = {m for m in meanings if m != "The command's output"}
        if len(kinds) > 1 or len(meanings) > 1:
            clashes.append(f"{o}: " + "; ".join(f"{c}: {_meaning(opt)!r} "
                                                 f"{type(opt.type).__name__}"
                                                 for c, opt in uses))
    assert not clashes, "one option name, several meanings:\n" + "\n".join(clashes)
    assert len(seen["--observer"]) >= 5  # evaluate, train, tune, estimate, live
    for _, opt in seen["--observer"]:  # choices from the registry, in every command
        assert isinstance(opt.type, click.Choice)
        assert set(opt.type.choices) <= set(observer_names())
    assert all(len(uses) == len(_commands()) for o, uses in seen.items() if o == "--quiet")


# ---------------------------------------------------------------- the old spellings
class _Called(Exception):
    pass


def _recorder(calls: list[tuple[tuple[Any, ...], dict[str, Any]]]) -> Any:
    def call(*args: Any, **kwargs: Any) -> None:
        calls.append((args, {k: v for k, v in kwargs.items() if k != "log"}))
        raise _Called
    return call


def _cases(tmp: Path) -> list[tuple[str, str, list[str], list[str], str]]:
    """(command, library function, the call's other arguments, old spelling + value, the
    new spelling + value) for every renamed option."""
    log = tmp / "log.parquet"
    log.write_bytes(b"")
    base = {"evaluate": ("evaluate", [str(log), "--observer", "kinematic"]),
            "train": ("train", [str(log), "--observer", "hybrid-mlp", "--out",
                                str(tmp / "m.sideslip")]),
            "tune": ("tune", [str(log)]),
            "simulate": ("simulate", []),
            "benchmark": ("benchmark", [])}
    values = {"--preset": "quick", "--seed": "7", "--seeds": "2"}
    out = []
    for name, cmd in _commands().items():
        assert isinstance(cmd, Command)
        for old, new in cmd.renamed.items():
            fn, args = base[name]
            news = [new] if isinstance(new, str) else list(new)
            v = values[old]
            out.append((name, fn, args, [old, v], [x for n in news for x in (n, v)]))
    return out


def test_old_spellings_warn_and_make_the_same_call(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    cases = _cases(tmp_path)
    assert {(c, o[0]) for c, _, _, o, _ in cases} >= {
        ("train", "--preset"), ("train", "--seed"), ("evaluate", "--seeds"),
        ("benchmark", "--preset"), ("benchmark", "--seed"), ("benchmark", "--seeds"),
        ("simulate", "--preset"), ("simulate", "--seed"), ("tune", "--seed")}
    for name, fn, args, old, new in cases:
        calls: list[tuple[tuple[Any, ...], dict[str, Any]]] = []
        monkeypatch.setattr(commands, fn, _recorder(calls))
        runner = CliRunner()
        o = runner.invoke(main, [name, *args, *old])
        n = runner.invoke(main, [name, *args, *new])
        assert isinstance(o.exception, _Called), (name, old, o.output)
        assert isinstance(n.exception, _Called), (name, new, n.output)
        assert f"warning: {old[0]} is deprecated in `sideslip {name}`" in o.output
        assert "deprecated" not in n.output
        assert calls[0] == calls[1], (name, old, new)
        # and the value reached the call (not the default)
        assert calls[0] != _default_call(runner, name, args, calls, monkeypatch, fn)


def _default_call(runner: CliRunner, name: str, args: list[str], calls: list[Any],
                  monkeypatch: pytest.MonkeyPatch, fn: str) -> Any:
    runner.invoke(main, [name, *args])
    return calls[-1]


def test_old_spelling_with_equals_sign(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[tuple[Any, ...], dict[str, Any]]] = []
    monkeypatch.setattr(commands, "benchmark", _recorder(calls))
    out = CliRunner().invoke(main, ["benchmark", "--seed=3"])
    assert "--seed is deprecated" in out.output
    assert calls[0][1]["seed"] == 3 and calls[0][1]["split_seed"] == 3


# ---------------------------------------------------------------- exit status
def test_a_failed_run_exits_1_a_usage_error_2(tmp_path: Path) -> None:
    runner = CliRunner()
    usage = runner.invoke(main, ["benchmark", "--no-such-option"])
    assert usage.exit_code == 2 and "No such option" in usage.output
    bad_value = runner.invoke(main, ["benchmark", "--data-preset", "huge"])
    assert bad_value.exit_code == 2
    log = tmp_path / "drive.csv"
    log.write_text("t_s,speed_mps\n0,1\n0.02,1\n")
    failed = runner.invoke(main, ["info", str(log)])  # not a log sideslip can read
    assert failed.exit_code == 1, failed.output
    assert failed.output.startswith("error: ") and len(failed.output.splitlines()) == 1
    refused = runner.invoke(main, ["train", str(log), "--observer", "hybrid-mlp", "--out",
                                   str(tmp_path / "m"), "--stream", "--labelled-every", "2"])
    assert refused.exit_code == 1 and "--labelled-every" in refused.output


def test_quiet_leaves_the_tables_and_the_summary(tmp_path: Path) -> None:
    """``--quiet``: no progress note on stderr; the result and the aligned summary on
    stdout, the JSON in its file only."""
    d = tmp_path / "data"
    for i in range(3):
        r = turning_recording(n=3000, seed=i, name=f"r{i}")
        write_canonical(r, d / f"{r.meta.name}.parquet")
    j = tmp_path / "r.json"
    runner = CliRunner()
    loud = runner.invoke(main, ["evaluate", "--observer", "ekf-dbm", str(d), "--json", str(j)])
    res = runner.invoke(main, ["evaluate", "--observer", "ekf-dbm", str(d), "--json", str(j),
                               "--quiet"])
    assert loud.exit_code == 0 and res.exit_code == 0, res.output
    assert loud.stderr != "" and res.stderr == ""
    assert res.stdout == loud.stdout
    assert "{" not in res.stdout  # no JSON on the console
    assert json.loads(j.read_text())["observer"] == "ekf-dbm"
    rows = res.stdout.splitlines()[-4:]
    assert [r.split()[0] for r in rows] == ["read", "fitted", "scored", "results"]
    starts = {len(r) - len(r[2:].lstrip(" ").split("  ", 1)[-1].lstrip()) for r in rows}
    assert len(starts) == 1, rows  # the values aligned in one column


def test_progress_bars_only_on_a_terminal_and_never_with_quiet() -> None:
    import io

    from tqdm import tqdm

    from sideslip.progress import bar_disable, set_quiet

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    set_quiet(False)  # as a command without --quiet leaves it
    log, tty = io.StringIO(), Terminal()
    for stream in (log, tty):
        for _ in tqdm(range(3), file=stream, disable=bar_disable()):
            pass
    assert log.getvalue() == ""  # a redirected log gets no carriage-return lines
    assert "3/3" in tty.getvalue()
    set_quiet(True)
    try:
        quiet = Terminal()
        for _ in tqdm(range(3), file=quiet, disable=bar_disable()):
            pass
        assert quiet.getvalue() == ""
    finally:
        set_quiet(False)
    assert bar_disable(wanted=False) is True
