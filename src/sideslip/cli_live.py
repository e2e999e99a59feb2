"""``sideslip live``: parse the options, call :func:`sideslip.commands.live.live`, show each step.

A command of its own module beside the others (:mod:`sideslip.cli` registers it); its shared
options from :mod:`.cli_options`.
"""

from __future__ import annotations

import math
import sys

import click

from .cli_options import command, model_option, note, observer_option, vehicle_option
from .commands.live import LiveStep, format_step, live
from .errors import ConfigError
from .io.live import AGE_PERIODS, MIN_AGE_S


def _max_ages(pairs: tuple[str, ...]) -> tuple[dict[str, float], float | None]:
    """``--max-age`` values: ``CHANNEL=SECONDS`` pairs, and a bare ``SECONDS`` for every
    channel (None where not given)."""
    per: dict[str, float] = {}
    every: float | None = None
    for p in pairs:
        key, eq, value = p.rpartition("=")
        try:
            seconds = float(value)
        except ValueError:
            raise click.BadParameter(f"{p!r} is not SECONDS or CHANNEL=SECONDS",
                                     param_hint="'--max-age'") from None
        if not (seconds > 0 and math.isfinite(seconds)):
            raise click.BadParameter(f"{p!r}: the age limit must be > 0 s",
                                     param_hint="'--max-age'")
        if eq:
            per[key.strip()] = seconds
        else:
            every = seconds
    return per, every


@command("live")
@click.option("--can", "can_spec", required=True, metavar="INTERFACE:CHANNEL",
              help="The bus, as a python-can interface and its channel: socketcan:can0, "
                   "virtual:vcan0, pcan:PCAN_USBBUS1, …")
@click.option("--mapping", required=True, type=click.Path(exists=True),
              help="Mapping TOML: a CAN mapping with its DBC ([log].dbc), as for a CAN log.")
@model_option()
@observer_option(learned=False, what="a physics observer with preset parameters, instead "
                                     "of --model")
@vehicle_option
@click.option("--bitrate", type=click.IntRange(min=1), default=None, metavar="BIT/S",
              help="Bus bit rate, e.g. 500000 (default: the interface's setting).")
@click.option("--out", "out_path", type=click.Path(), default=None,
              help="Also write the estimates to this .mcap file (ROS 2 topic "
                   "/sideslip/estimate at the frames' time stamps), streamed as they come.")
@click.option("--publish-message", default=None, metavar="NAME",
              help="Also send each estimate on the bus as this message of the DBC.")
@click.option("--publish-signals", default=None, metavar="beta=SIG[,sigma=SIG][,valid=SIG]",
              help="The signals of --publish-message that carry β̂ and σ (in their DBC "
                   "angle unit) and validity (1/0).")
@click.option("--duration", "duration_s", type=float, default=None, metavar="SECONDS",
              help="Stop after this long, s (bus time or wall time, whichever comes first; "
                   "default: no limit).")
@click.option("--max-frames", type=click.IntRange(min=1), default=None, metavar="N",
              help="Stop after this many frames (default: no limit).")
@click.option("--max-age", "max_age", multiple=True, metavar="[CHANNEL=]SECONDS",
              help=f"Age limit of a channel (repeatable), or of every channel: older values "
                   f"make a step invalid. Default: max({AGE_PERIODS:g} periods of the "
                   f"channel's observed rate, {MIN_AGE_S:g} s).")
@click.option("--log-lines", is_flag=True, default=False,
              help="One line per step (the default where stdout is not a terminal), instead "
                   "of one line updated in place.")
def live_command(can_spec: str, mapping: str, model: str | None, observer_name: str | None,
                 vehicle: str | None, bitrate: int | None, out_path: str | None,
                 publish_message: str | None, publish_signals: str | None,
                 duration_s: float | None, max_frames: int | None, max_age: tuple[str, ...],
                 log_lines: bool) -> None:
    """Estimate β on a CAN bus as its frames arrive: decoded with the mapping's DBC, sampled
    at the observer rate on the frames' time stamps; prints β̂ ± σ and validity (a stale
    channel makes a step invalid and is named with its age); stops on --duration,
    --max-frames or Ctrl-C."""
    if out_path is not None and not out_path.lower().endswith(".mcap"):
        raise ConfigError(f"--out {out_path}: sideslip live writes an MCAP file (.mcap)")
    per_channel, every = _max_ages(max_age)
    in_place = not log_lines and sys.stdout.isatty()
    shown = {"line": False, "idle": False}

    def show(step: LiveStep) -> None:
        shown["idle"] = False
        if in_place:
            click.echo(f"\r{format_step(step)}\x1b[K", nl=False)
            shown["line"] = True
        else:
            click.echo(format_step(step))

    def idle(seconds: float) -> None:
        if seconds < 1.0:
            return
        if in_place:
            click.echo(f"\rno frame for {seconds:.1f} s\x1b[K", nl=False)
            shown["line"] = True
        elif not shown["idle"]:
            shown["idle"] = True
            click.echo(f"no frame for {seconds:.1f} s", err=True)

    def log(message: str) -> None:
        if shown["line"]:
            click.echo("")
            shown["line"] = False
        note(message)

    run = live(can_spec, mapping=mapping, model=model, observer_name=observer_name,
               vehicle=vehicle, bitrate=bitrate, out_path=out_path,
               publish_message=publish_message, publish_signals=publish_signals,
               duration_s=duration_s, max_frames=max_frames, max_age_s=per_channel,
               every_age_s=every,
               on_step=show, on_idle=idle, log=log)
    if shown["line"]:
        click.echo("")
    stale = ", ".join(f"{c} in {n}" for c, n in run.n_stale.items())
    click.echo(f"{run.n_frames} frames, {run.n_steps} estimates ({run.n_invalid} invalid"
               + (f"; stale: {stale}" if stale else "") + ")"
               + (f"; wrote {run.out_path}" if run.out_path else "")
               + (f"; published {run.n_published} {publish_message}" if publish_message else "")
               + ("; stopped by Ctrl-C" if run.interrupted else ""))
    if run.never_seen:
        click.echo(f"error: no frame of {', '.join(run.never_seen)} came: no estimate could be "
                   "made (is it the right bus and mapping?)", err=True)
        sys.exit(1)
