"""What a node started by hand (``ros2 run dct_sim <node>``) tells its user, through the ROS
logger: one line when it is ready (its role, its ``ROS_DOMAIN_ID``, what it waits for), one
when a run starts and one when it ends (steps, wall time, outcome). Never per step: a line
costs a logger call and a write, so only these few (docs/NODES.md, "Running by hand").

Under ``dct-sim run`` the lines go to the node logs (every node's stdout and stderr are its log
file), so the command's own output is unchanged.
"""
from __future__ import annotations

import os
import time


def domain_id(node) -> int:
    """The ROS domain the node's context is on (``ROS_DOMAIN_ID``, 0 if unset)."""
    try:
        return int(node.context.get_domain_id())
    except Exception:   # noqa: BLE001 - an rclpy without it: what the environment says
        value = os.environ.get("ROS_DOMAIN_ID", "").strip()
        return int(value) if value.isdigit() else 0


def ready(node, role: str, waits_for: str = "sim_clock's START", joined: bool = True) -> None:
    """``joined as plant, waiting for sim_clock's START on domain 17`` (``joined`` false:
    ``ready as sim_clock, ...``)."""
    node.get_logger().info(f"{'joined' if joined else 'ready'} as {role}, waiting for "
                           f"{waits_for} on domain {domain_id(node)}")


def run_started(node, run_id: int, exchange_step_s: float, roster, extra: str = "") -> float:
    """``run 123 started: exchange step 0.001 s, roster engine, actuator, ...``; returns the
    wall clock (monotonic) of the start, for :func:`run_ended`."""
    node.get_logger().info(f"run {run_id} started: exchange step {exchange_step_s:g} s, "
                           f"roster {', '.join(roster)}" + (f"; {extra}" if extra else ""))
    return time.monotonic()


def run_ended(node, run_id: int, steps: int, started_s: float | None, outcome: str,
              then: str = "waiting for the next run", error: bool = False) -> None:
    """``run 123 ended: done, 209 steps in 0.412 s wall; waiting for the next run``."""
    wall = "" if started_s is None else f" in {time.monotonic() - started_s:.3f} s wall"
    text = f"run {run_id} ended: {outcome}, {max(steps, 0)} steps{wall}" + \
        (f"; {then}" if then else "")
    log = node.get_logger()
    if error:         # two call sites: rclpy refuses one site logging at two severities
        log.error(text)
    else:
        log.info(text)
