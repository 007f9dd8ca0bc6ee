"""An independent bag checker for the reliability tests: the `mcap` library with
`mcap-ros2-support` only (no dct_sim import), as a user's tool would read a bag.

``read_bag(path)`` -> :class:`BagContents`: every decoded message of the four lockstep data
topics and the run status, whether the file has its summary (finalized) or was cut short
(read chunk by chunk up to the cut), and metadata.yaml.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

DATA_TOPICS = ("/dct/plant/state", "/dct/engine/output", "/dct/actuator/output",
               "/dct/tcu/command")
STATUS = "/dct/run/status"
STATE_WAITING, STATE_RUNNING, STATE_DONE, STATE_FAILED = 0, 1, 2, 3


@dataclass
class BagContents:
    path: Path
    finalized: bool                              # summary and footer present
    messages: dict[str, list] = field(default_factory=dict)   # topic -> decoded messages
    metadata: dict = field(default_factory=dict)
    summary_count: int | None = None             # message count in the MCAP summary

    def steps(self, topic: str, run_id: int) -> set[int]:
        return {int(m.step) for m in self.messages.get(topic, []) if int(m.run_id) == run_id}

    def complete_steps(self, run_id: int) -> set[int]:
        """Steps of ``run_id`` with a message on every data topic."""
        sets = [self.steps(t, run_id) for t in DATA_TOPICS]
        return set.intersection(*sets) if sets else set()

    def statuses(self, run_id: int | None = None) -> list:
        return [m for m in self.messages.get(STATUS, [])
                if run_id is None or int(m.run_id) == run_id]

    def run_ids(self) -> set[int]:
        return {int(m.run_id) for t in DATA_TOPICS for m in self.messages.get(t, [])}


def read_bag(path: Path) -> BagContents:
    from mcap.exceptions import EndOfFile, McapError
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = Path(path)
    files = sorted(path.glob("*.mcap"))
    assert len(files) == 1, f"{path}: expected one .mcap file, found {files}"
    meta = yaml.safe_load((path / "metadata.yaml").read_text()) if \
        (path / "metadata.yaml").is_file() else {}
    out = BagContents(path, finalized=False, metadata=meta or {})
    topics = list(DATA_TOPICS) + [STATUS]
    out.messages = {t: [] for t in topics}
    with open(files[0], "rb") as fh:
        try:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            out.finalized = summary is not None
            out.summary_count = summary.statistics.message_count if summary else None
            for _schema, channel, _message, decoded in reader.iter_decoded_messages(topics=topics):
                out.messages[channel.topic].append(decoded)
            return out
        except (McapError, EndOfFile, ValueError):
            pass
    # no footer: read the complete chunks one after the other, up to the cut
    out.finalized = False
    out.messages = {t: [] for t in topics}
    with open(files[0], "rb") as fh:
        reader = NonSeekingReader(fh, decoder_factories=[DecoderFactory()])
        try:      # in file order (log-time order would sort everything before yielding)
            for _schema, channel, _message, decoded in reader.iter_decoded_messages(
                    topics=topics, log_time_order=False):
                out.messages[channel.topic].append(decoded)
        except (McapError, EndOfFile):
            pass
    return out


FLOAT_FIELDS = {
    "/dct/plant/state": ("sleeve_position_m", "sleeve_velocity_m_s", "sleeve_force_n",
                         "cone_torque_nm", "chamfer_torque_nm", "sync_torque_nm",
                         "slip_speed_rad_s", "engine_speed_rad_s", "engine_crank_angle_rad",
                         "vehicle_resistance_torque_nm", "angle_rad", "speed_rad_s"),
    "/dct/engine/output": ("torque_nm", "crank_angle_rad", "speed_rad_s", "throttle"),
    "/dct/actuator/output": ("chamber1_pressure_pa", "chamber2_pressure_pa",
                             "supply_pressure_pa", "exhaust_pressure_pa", "piston_force_n",
                             "force_velocity_gradient_n_s_m", "sleeve_position_m",
                             "sleeve_velocity_m_s"),
}


def nonfinite_messages(bag: BagContents) -> list[str]:
    """``topic step field`` of every recorded data message holding a NaN or infinity."""
    bad = []
    for topic, names in FLOAT_FIELDS.items():
        for m in bag.messages.get(topic, []):
            for name in names:
                v = getattr(m, name)
                values = v if isinstance(v, (list, tuple)) else [v]
                if not all(math.isfinite(x) for x in values):
                    bad.append(f"{topic} step {m.step} {name}")
    return bad
