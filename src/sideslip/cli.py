"""The ``sideslip`` command line: parse -> configuration -> one library call per subcommand.

The commands live by concept in :mod:`.cli_fit` (evaluate, train, tune), :mod:`.cli_data`
(info, estimate, identify, export, simulate, plot-dataset), :mod:`.cli_benchmark` and
:mod:`.cli_live`; their shared options in :mod:`.cli_options`.

Exit status: 0 done; 1 the run failed (an error of ours, :class:`~sideslip.errors.SideslipError`,
or of the system: a file, memory), printed as one line (``--debug``: the traceback); 2 a usage
error (an unknown option, a bad value: click's convention).
"""

from __future__ import annotations

import os
import sys
from typing import Any

import click

from .cli_benchmark import benchmark
from .cli_data import estimate, export, identify, info, plot_dataset_cmd, simulate
from .cli_fit import evaluate, train, tune
from .cli_live import live_command
from .errors import SideslipError

#: Exit status of a failed run (2 is click's, for a usage error).
FAILED = 1


class _Ctx:
    debug = False


class SideslipGroup(click.Group):
    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except SideslipError as e:
            if _Ctx.debug:
                raise
            click.echo(f"error: {e}", err=True)
            ctx.exit(FAILED)
        except BrokenPipeError:  # output piped into `head` etc.: stop quietly
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            ctx.exit(0)
        except (OSError, MemoryError) as e:
            if _Ctx.debug:
                raise
            click.echo(f"error: {type(e).__name__}: {e}", err=True)
            ctx.exit(FAILED)


@click.group(cls=SideslipGroup, context_settings={"help_option_names": ["-h", "--help"],
                                                   "max_content_width": 100})
@click.option("--debug", is_flag=True, help="Show tracebacks on errors.")
@click.version_option(package_name="sideslip")
def main(debug: bool) -> None:
    """Side-slip angle estimation: kinematic, EKF and hybrid learned observers.

    Exit status: 0 done, 1 the run failed, 2 a usage error.
    """
    _Ctx.debug = debug


for _cmd in (info, evaluate, train, estimate, identify, tune, export, simulate,
             plot_dataset_cmd, benchmark, live_command):
    main.add_command(_cmd)

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
