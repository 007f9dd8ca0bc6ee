"""`dct-sim`: the command line. Each subcommand lives in its own module, imported on use.

A subcommand module provides ``add_arguments(parser)`` and ``run(args) -> int``.
Errors the user can fix (bad config, bad bag, missing node) end with one line on stderr and a
non-zero exit code, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from dct_sim.errors import UserError  # noqa: F401  (also dct_sim.cli.UserError, as before)
from dct_sim.rosenv import default_ros_environment

# name -> (module, one-line help). Later work adds its commands here.
COMMANDS: dict[str, tuple[str, str]] = {
    "doctor": ("dct_sim.doctor", "check the installation: rclpy, rmw, messages, ament index, DDS scope"),
    "run": ("dct_sim.run", "run the scenario distributed: every node its own process, lockstep, recorded to a bag"),
    "reference": ("dct_sim.reference", "run the paper's scenario in one process (no ROS): timeseries.npz + summary.json"),
    "fft": ("dct_sim.analysis.fft", "spectra of the sleeve relative vibration (sync/indexing windows) and their peaks"),
    "plot": ("dct_sim.analysis.plots", "the paper's figures (Figs. 6-14) from a bag as PNGs, optionally two runs overlaid"),
    "replay": ("dct_sim.nodes.replay", "publish a recorded bag on its topics with /clock from the recorded stamps"),
    "eigen": ("dct_sim.analysis.eigen", "damped natural frequencies and damping ratios vs the paper's Table 2"),
    "report": ("dct_sim.analysis.report", "one self-contained HTML page of a bag: summary, timeline, "
                                          "Figs. 6-14, spectra, completeness, parameters, reference"),
    "summary": ("dct_sim.summary", "the engagement summary of a recorded bag (as dct-sim run prints it)"),
    "sweep": ("dct_sim.sweep", "a parameter study on the monolithic reference: CSV, Parquet, plots; local or Dask"),
    "study": ("dct_sim.study.cli", "named studies on the monolithic reference: `study engagement`, "
                                   "the engagement peaks over tooth landing x crank phase"),
}




def _parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the chosen command's module is imported (its arguments), so that
    `dct-sim run` does not pay for SciPy and Matplotlib of the analysis commands."""
    argv = sys.argv[1:] if argv is None else argv
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = argparse.ArgumentParser(
        prog="dct-sim",
        description="Synchroniser engagement in a dual clutch transmission powertrain: "
                    "ROS 2 co-simulation, monolithic reference, recording and analysis.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if name == chosen:
            importlib.import_module(module).add_arguments(p)
    return parser




def main(argv: list[str] | None = None) -> int:
    default_ros_environment()
    try:
        args = _parser(argv).parse_args(argv)
        from dct_sim.schema import ConfigError
    except KeyboardInterrupt:           # Ctrl-C that early: one line, no traceback
        print("dct-sim: interrupted", file=sys.stderr)
        return 130
    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except (UserError, ConfigError) as err:
        print(f"dct-sim {args.command}: error: {err}", file=sys.stderr)
        return getattr(err, "code", 2)
    except KeyboardInterrupt:
        print(f"dct-sim {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    # run as `python -m dct_sim.cli`: use the importable module, so that the UserError the
    # subcommands raise is the class main() catches
    from dct_sim import cli as _cli
    sys.exit(_cli.main())
