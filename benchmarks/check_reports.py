"""Check benchmark report folders against the report rules (tests/report_rules.py: figures,
tables, ranges, settings, n = 0 rows, the paper's figures, and in headless Chromium the
rendered images, tables and unwrapped values).

    python benchmarks/check_reports.py report-paper report-stanford-250lm report-me227-2021

Prints each folder's broken rules (none: "ok") and exits 1 if any folder breaks one. The
legends' rule needs the figures as objects: tests/test_report_html.py and
tests/test_report_real.py check it while the reports are written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.report_rules import check_report, chromium  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--no-browser", action="store_true", help="skip the Chromium checks")
    args = ap.parse_args()
    browser = None if args.no_browser else chromium()
    if browser is None and not args.no_browser:
        print("no Chromium on this machine: the rendered checks are skipped")
    failed = False
    for folder in args.folders:
        broken = check_report(folder, browser)
        print(f"{folder}: {'ok' if not broken else f'{len(broken)} rule(s) broken'}")
        for b in broken:
            print(f"  {b}")
        failed |= bool(broken)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
