"""Issue 10, item 6: hostile configuration files and arguments. Each is refused by the real
`dct-sim run` (or `reference`) before anything starts: exit 2, one line naming the file or
option and what is wrong (the right culprit), no traceback, never a hang or unbounded read."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dct_sim.config import MAX_CONFIG_BYTES, config_dir

DCT_SIM = str(Path(sys.executable).parent / "dct-sim")
SECRET = "s3cr3t-token-do-not-echo"


def _config(tmp_path: Path, edit: dict | None = None) -> Path:
    """A copy of the shipped config in tmp_path/cfg; ``edit``: file -> (old, new) text
    replacement (or a list of them), or the whole new content as bytes."""
    cfg = tmp_path / "cfg"
    cfg.mkdir(exist_ok=True)
    for f in config_dir().glob("*.yaml"):
        shutil.copy(f, cfg / f.name)
    for name, change in (edit or {}).items():
        if isinstance(change, bytes):
            (cfg / name).write_bytes(change)
        else:
            text = (cfg / name).read_text()
            for old, new in (change if isinstance(change, list) else [change]):
                assert old in text, (name, old)
                text = text.replace(old, new, 1)
            (cfg / name).write_text(text)
    return cfg / "scenario_paper.yaml"


def _refused(argv: list[str], tmp_path: Path, timeout: float = 30.0) -> str:
    """Run dct-sim; assert exit 2, one line on stderr, no traceback, no bag; the line."""
    out = tmp_path / "bag"
    if argv[0] == "run" and "--out" not in argv:
        argv = argv + ["--out", str(out)]
    t0 = time.monotonic()
    proc = subprocess.run([DCT_SIM, *argv], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)
    elapsed = time.monotonic() - t0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (argv, proc.returncode, proc.stderr, proc.stdout)
    assert len(lines) == 1, (argv, proc.stderr)
    assert "Traceback" not in proc.stderr + proc.stdout
    assert "error:" in lines[0]
    assert not out.exists(), "something was started"
    assert elapsed < 10.0, f"took {elapsed:.1f} s"
    return lines[0]


@pytest.mark.parametrize("case", [
    "non-utf8-scenario", "non-utf8-include", "huge-int-digits", "int-over-64-bits",
    "deep-nesting", "duplicate-key", "duplicate-key-include", "alias",
])
def test_hostile_yaml_is_refused_with_one_line_naming_file_and_line(tmp_path, case):
    edits = {
        "non-utf8-scenario": ("scenario_paper.yaml", ("throttle: 0.5", "throttle: 0.5 # \xff")),
        "non-utf8-include": ("powertrain.yaml", None),
        "huge-int-digits": ("scenario_paper.yaml", ("target_gear: 4", "target_gear: " + "9" * 200_000)),
        "int-over-64-bits": ("scenario_paper.yaml", ("target_gear: 4", "target_gear: " + str(2 ** 70))),
        "deep-nesting": ("vehicle.yaml", None),
        "duplicate-key": ("scenario_paper.yaml", ("  throttle: 0.5", "  throttle: 0.5\n  throttle: 0.9")),
        "duplicate-key-include": ("hydraulics.yaml", ("exhaust_pressure_pa:", "supply_pressure_pa: 1.0e6\nexhaust_pressure_pa:")),
        "alias": ("scenario_paper.yaml", ("throttle: 0.5", "throttle: &t 0.5\n  end_after_lockup_s2: *t")),
    }
    name, change = edits[case]
    if case == "non-utf8-scenario":
        data = (config_dir() / name).read_bytes().replace(b"throttle: 0.5", b"throttle: 0.5 # \xff\xfe", 1)
        change = data
    elif case == "non-utf8-include":
        change = (config_dir() / name).read_bytes() + b"\n# caf\xe9\n"
    elif case == "deep-nesting":
        change = b"x: " + b"[" * 20_000 + b"]" * 20_000 + b"\n"
    scenario = _config(tmp_path, {name: change})
    line = _refused(["run", "--config", str(scenario)], tmp_path)
    assert str(scenario.parent / name) in line, line
    expect = {
        "non-utf8-scenario": "not UTF-8", "non-utf8-include": "not UTF-8",
        "huge-int-digits": "64 bits", "int-over-64-bits": "64 bits",
        "deep-nesting": "nested at most", "duplicate-key": "throttle",
        "duplicate-key-include": "supply_pressure_pa", "alias": "alias",
    }[case]
    assert expect in line, line
    if case in ("non-utf8-scenario", "non-utf8-include", "duplicate-key", "duplicate-key-include",
                "deep-nesting", "huge-int-digits"):
        assert "line " in line, line
    if case.startswith("duplicate"):
        assert "first at line" in line, line


def test_device_fifo_directory_and_50_mb_file_are_refused_before_reading(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)                               # opening it for reading would block
    big = tmp_path / "big.yaml"
    with open(big, "wb") as fh:                   # 50 MB of valid-looking YAML
        fh.write(b"scenario:\n")
        fh.write(b"  # " + b"x" * 1000 + b"\n")
        fh.truncate(50 * 1024 * 1024)
    for target, what in (("/dev/zero", "character device"), (str(fifo), "named pipe"),
                         (str(tmp_path), "directory"), (str(big), "limit of")):
        t0 = time.monotonic()
        line = _refused(["run", "--config", target], tmp_path, timeout=20)
        assert time.monotonic() - t0 < 5.0
        assert target in line and what in line, line
    assert big.stat().st_size > MAX_CONFIG_BYTES


def test_include_may_not_leave_the_configuration_folder_nor_echo_another_file(tmp_path):
    outside = tmp_path / "private.yaml"
    outside.write_text(f"token: {SECRET}\n")
    for name in ("../private.yaml", str(outside)):
        scenario = _config(tmp_path, {"scenario_paper.yaml":
                                      ("powertrain: powertrain.yaml", f"powertrain: {name}")})
        line = _refused(["run", "--config", str(scenario)], tmp_path)
        assert "include.powertrain" in line and "folder" in line, line
        assert SECRET not in line
    # a symlink inside the folder that points outside is the same
    scenario = _config(tmp_path, {"scenario_paper.yaml":
                                  ("powertrain: powertrain.yaml", "powertrain: link.yaml")})
    (scenario.parent / "link.yaml").symlink_to(outside)
    line = _refused(["run", "--config", str(scenario)], tmp_path)
    assert "include.powertrain" in line and SECRET not in line, line
    # a file in a subfolder is fine (loads)
    from dct_sim.config import load_config
    sub = scenario.parent / "models"
    sub.mkdir()
    shutil.copy(config_dir() / "powertrain.yaml", sub / "powertrain.yaml")
    (scenario.parent / "link.yaml").unlink()
    scenario.write_text(scenario.read_text().replace("powertrain: link.yaml",
                                                     "powertrain: models/powertrain.yaml"))
    assert load_config(scenario).powertrain is not None


@pytest.mark.parametrize("key,change,culprit", [
    ("exchange", [("exchange_step_s: 1.0e-3", "exchange_step_s: 1.0e-9"),
                  ("plant_max_sub_step_s: 1.0e-5", "plant_max_sub_step_s: 1.0e-9"),
                  ("plant_input_sub_step_s: 1.0e-4", "plant_input_sub_step_s: 1.0e-9")],
     "scenario.exchange_step_s"),
    ("sub", ("plant_max_sub_step_s: 1.0e-5", "plant_max_sub_step_s: 1.0e-13"),
     "scenario.plant_max_sub_step_s"),
    ("end", ("end_time_s: 0.4", "end_time_s: 40000000.0"), "scenario.exchange_step_s"),
    ("before-actuation", ("end_time_s: 0.4", "end_time_s: 0.03"), "scenario.end_time_s"),
])
def test_step_count_and_cross_field_inconsistencies(tmp_path, key, change, culprit):
    scenario = _config(tmp_path, {"scenario_paper.yaml": change})
    for cmd in (["run"], ["reference", "--out", str(tmp_path / "ref")]):
        line = _refused(cmd + ["--config", str(scenario)], tmp_path)
        assert culprit in line, line
        assert ("steps" in line) if key != "before-actuation" else ("actuation" in line), line
    assert not (tmp_path / "ref").exists()


def test_hydraulics_sub_step_is_bounded_too(tmp_path):
    scenario = _config(tmp_path, {"hydraulics.yaml": ("sub_step_s: 1.0e-5", "sub_step_s: 1.0e-14")})
    line = _refused(["run", "--config", str(scenario)], tmp_path)
    assert "hydraulics.sub_step_s" in line and "steps" in line, line


def test_output_paths_are_checked_before_anything_starts(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("keep\n")
    cases = [
        (["--summary-json", str(afile / "s.json")], "--summary-json", "cannot create"),
        (["--summary-json", str(tmp_path)], "--summary-json", "is a directory"),
        (["--summary-json", str(tmp_path / "bag" / "s.json")], "--summary-json", "inside the bag"),
        (["--exchange-step", "1e-12"], "--exchange-step", "steps"),
        (["--out", str(afile / "bag")], "--out", "cannot create"),
    ]
    if os.geteuid() == 0:
        cases.append((["--summary-json", "/proc/dct_sim_summary.json"], "--summary-json",
                      "cannot write"))
    for extra, option, what in cases:
        line = _refused(["run", *extra], tmp_path)
        assert option in line and what in line, line
    assert afile.read_text() == "keep\n"
    line = _refused(["reference", "--out", str(afile / "ref")], tmp_path)
    assert "--out" in line and "cannot create" in line, line


def test_analysis_commands_check_their_config_and_output_first(tmp_path):
    """fft/plot --out and --config, eigen --config: the same checks (formerly a traceback after
    the analysis, and `eigen --config /dev/zero` grew until killed)."""
    from dct_sim.bags.synthetic import SyntheticSpec, write_synthetic_bag
    bag = tmp_path / "syn"
    write_synthetic_bag(bag, SyntheticSpec(duration_s=0.2))
    afile = tmp_path / "afile"
    afile.write_text("")
    outside = tmp_path / "private.yaml"
    outside.write_text(f"token: {SECRET}\n")
    escape = tmp_path / "cfg" / "scenario.yaml"
    escape.parent.mkdir()
    escape.write_text("include: {powertrain: ../private.yaml}\n")
    cases = [
        (["fft", str(bag), "--out", str(afile / "x")], "--out"),
        (["plot", str(bag), "--out", str(afile / "x")], "--out"),
        (["fft", str(bag), "--config", "/dev/zero"], "character device"),
        (["plot", str(bag), "--out", str(tmp_path / "figs"), "--config", "/dev/zero"],
         "character device"),
        (["eigen", "--config", "/dev/zero"], "character device"),
        (["eigen", "--config", str(escape)], "include.powertrain"),
    ]
    for argv, what in cases:
        line = _refused(argv, tmp_path, timeout=60)
        assert what in line and SECRET not in line, line
    assert not (tmp_path / "figs").exists()
