"""`dct-sim summary BAG`: the engagement summary of a recorded run, as `dct-sim run` prints it.

``--json`` prints the summary in the schema of ``dct-sim run --summary-json`` (and of
``dct-sim reference``'s summary.json). Any bag this project records: a lockstep run, a run with
a free-running TCU, a bag cut short (then ``"complete": false`` and ``"incomplete"`` say what is
missing, and one warning line goes to stderr). ``dct_sim.bags.summary`` does the work.

Exit codes: 0 summary printed (even of an incomplete bag), 1 the bag holds no readable run
(missing, corrupt, foreign: one line), 2 bad arguments.
"""
from __future__ import annotations

import json
import sys

from dct_sim.errors import UserError


def add_arguments(parser) -> None:
    parser.add_argument("bag", metavar="BAG", help="bag directory (or one .mcap file)")
    parser.add_argument("--json", action="store_true",
                        help="print the summary as JSON (the schema of dct-sim run --summary-json)")
    parser.add_argument("--run-id", type=int, default=None, metavar="ID",
                        help="which run of the bag (default: the last one that has step 0)")
    from dct_sim.options import add_exchange_step_argument
    add_exchange_step_argument(parser, "exchange (coupling) step in s (default: recovered from "
                                       "the header stamps)")


def run(args) -> int:
    from dct_sim.bags.summary import SummaryError, bag_summary, format_text
    if args.exchange_step is not None and not (0 < args.exchange_step <= 1e-2):
        raise UserError(f"--exchange-step {args.exchange_step}: expected a step in (0, 0.01] s")
    try:
        result = bag_summary(args.bag, exchange_step_s=args.exchange_step, run_id=args.run_id)
    except SummaryError as err:
        raise UserError(str(err), code=1) from None
    if not result.complete:
        print(f"dct-sim summary: warning: {args.bag} is incomplete, summary of the "
              f"{result.steps} steps read: " + "; ".join(result.problems), file=sys.stderr)
    if args.json:
        print(json.dumps(result.summary, indent=2))
    else:
        print(format_text(result, args.bag))
    return 0
