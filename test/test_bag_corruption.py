"""Issue 10, item 5: the analysis commands verify what they read. A real bag recorded by
`dct-sim run` is damaged in each way (flipped bits in a chunk, garbage compressed data, cut
short, bad schema, a wrong type on a known topic, non-UTF-8 / broken / foreign metadata.yaml,
a damaged summary, not MCAP at all); `fft`, `plot` and `replay` each refuse it with one line
naming the file and the damage, a non-zero exit code, no traceback and no result. With
`--allow-partial` a damaged (not foreign) bag is analysed up to its first damage with one
warning line saying what was skipped."""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from bag_corrupt import chunk_spans, copy_bag, flip_bits, overwrite, rewrite
from conftest import VENV_BIN

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")


@pytest.fixture(scope="module")
def real_bag(module_procs, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("real") / "paper"
    # at a 0.1 ms exchange step: ~10 chunks (the recorder closes one at least every second),
    # so that damage in a late one leaves whole windows before it
    child = module_procs.start([DCT_SIM, "run", "--out", str(out), "--quiet",
                                "--exchange-step", "1e-4"], name="run")
    assert child.wait(240) == 0, child.describe()
    mcap = next(out.glob("*.mcap"))
    assert len(chunk_spans(mcap)) >= 4
    return out


def _meta(d: Path, data: bytes) -> None:
    (d / "metadata.yaml").write_bytes(data)


def _meta_edit(d: Path, change) -> None:
    import yaml
    data = yaml.safe_load((d / "metadata.yaml").read_text())
    change(data["rosbag2_bagfile_information"])
    (d / "metadata.yaml").write_text(yaml.safe_dump(data, sort_keys=False))


# name -> (damage(bag dir, mcap file, pristine mcap, chunk spans), words the line must hold,
#          foreign: refused even with --allow-partial)
CORRUPTIONS = {
    # zstd notices some flips itself (cannot decompress), the chunk CRC catches the others
    "bits-flipped-in-a-chunk": (lambda d, m, src, sp: flip_bits(m, sp[-3][2] + sp[-3][1] // 2),
                                ["chunk", "at byte"], False),
    "chunk-crc-field-flipped": (lambda d, m, src, sp: flip_bits(m, sp[-3][0] + 33, 1),
                                ["chunk", "CRC mismatch"], False),
    "garbage-compressed-data": (lambda d, m, src, sp: overwrite(m, sp[2][2] + 8, os.urandom(64)),
                                ["chunk", "decompress"], False),
    "cut-short": (lambda d, m, src, sp: os.truncate(m, sp[-2][0] + 100),
                  ["cut short", "did not finish"], False),
    "cut-to-a-few-bytes": (lambda d, m, src, sp: os.truncate(m, 5), ["cut short"], False),
    "summary-damaged": (lambda d, m, src, sp: flip_bits(m, m.stat().st_size - 200, 1),
                        ["summary"], False),
    "metadata-not-utf8": (lambda d, m, src, sp: _meta(d, b"\xff\xfe" + (d / "metadata.yaml")
                                                     .read_bytes()),
                          ["metadata.yaml", "UTF-8"], False),
    "metadata-broken-yaml": (lambda d, m, src, sp: _meta(d, b"rosbag2_bagfile_information: [\n"),
                             ["metadata.yaml", "not YAML"], False),
    "metadata-foreign": (lambda d, m, src, sp: _meta(d, b"- just\n- a list\n"),
                         ["metadata.yaml", "rosbag2"], False),
    "metadata-counts-lie": (lambda d, m, src, sp: _meta(d, (d / "metadata.yaml").read_bytes()
                                                       .replace(b"message_count: ",
                                                                b"message_count: 1", 1)),
                            ["metadata.yaml", "counts"], False),
    "metadata-lists-a-missing-file": (lambda d, m, src, sp: _meta_edit(
        d, lambda info: info["relative_file_paths"].append("paper_1.mcap")),
        ["paper_1.mcap", "missing"], False),
    "bad-schema": (lambda d, m, src, sp: rewrite(src, m, schema_edit=lambda n, data: (
        n, data.replace(b"float64", b"flaot64 ]]"))), ["schema", "cannot be parsed"], True),
    "wrong-type-on-a-known-topic": (lambda d, m, src, sp: rewrite(
        src, m, channel_type={"/dct/plant/state": "dct_interfaces/msg/EngineOutput"}),
        ["/dct/plant/state", "expected dct_interfaces/msg/PlantState"], True),
    "not-mcap": (lambda d, m, src, sp: m.write_bytes(os.urandom(4096)), ["not an MCAP file"],
                 True),
    "not-ros2": (lambda d, m, src, sp: rewrite(src, m, profile="x-json"), ["not a ROS 2 bag"],
                 True),
}


@pytest.fixture(scope="module")
def damaged(real_bag, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("damaged")
    src = next(real_bag.glob("*.mcap"))
    spans = chunk_spans(src)
    out = {}
    for name, (damage, _words, _foreign) in CORRUPTIONS.items():
        d = root / name
        damage(d, copy_bag(real_bag, d), src, spans)
        out[name] = d
    return out


def _run(*argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([DCT_SIM, *argv], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def _run_all(argvs: dict[str, list[str]], timeout: float = 60.0) -> dict:
    """Run the commands at once (they only read the bag); name -> CompletedProcess."""
    procs = {k: subprocess.Popen([DCT_SIM, *a], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 stdin=subprocess.DEVNULL, text=True)
             for k, a in argvs.items()}
    out = {}
    for k, p in procs.items():
        try:
            so, se = p.communicate(timeout=timeout)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        out[k] = subprocess.CompletedProcess(p.args, p.returncode, so, se)
    return out


def _commands(bag: Path, tmp: Path) -> dict[str, list[str]]:
    return {"fft": ["fft", str(bag), "--json"],
            "plot": ["plot", str(bag), "--out", str(tmp / "figs")],
            "report": ["report", str(bag), "--out", str(tmp / "figs" / "report.html")],
            "replay": ["replay", str(bag), "--rate", "0"]}


def _check_refusal(cmd: str, bag: Path, code, out: str, err: str, words, tmp_path) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code != 0, (cmd, out[-500:], err)
    assert len(lines) == 1, (cmd, err)
    assert "Traceback" not in err + out
    line = lines[0]
    assert line.startswith(f"dct-sim {cmd}: error: {bag}"), line       # names the file
    for w in words:
        assert w in line, (cmd, w, line)
    assert out.strip() == "", (cmd, out[:300])                          # never a silent result
    assert not (tmp_path / "figs").exists()


@pytest.mark.parametrize("name", list(CORRUPTIONS))
def test_every_analysis_command_refuses_a_damaged_bag_in_one_line(damaged, tmp_path, capsys,
                                                                  name):
    """Each command on each damage: in this process through the command line's main()
    (cheap: the bag is verified once), and one of them (in turn) as its own process."""
    from dct_sim import cli
    _damage, words, _foreign = CORRUPTIONS[name]
    bag = damaged[name]
    commands = _commands(bag, tmp_path)
    for cmd, argv in commands.items():
        code = cli.main(argv)            # an exception escaping here would be a traceback
        cap = capsys.readouterr()
        _check_refusal(cmd, bag, code, cap.out, cap.err, words, tmp_path)
    cmd = list(commands)[list(CORRUPTIONS).index(name) % len(commands)]
    proc = _run(*commands[cmd])
    _check_refusal(cmd, bag, proc.returncode, proc.stdout, proc.stderr, words, tmp_path)


def test_the_pristine_bag_passes_every_command(real_bag, tmp_path):
    """No false alarm on a real bag (plot and report read it as fft does; their output:
    test_plots.py, test_report.py)."""
    commands = _commands(real_bag, tmp_path)
    del commands["plot"], commands["report"]
    for cmd, proc in _run_all(commands).items():
        assert proc.returncode == 0, (cmd, proc.stderr)
        assert "warning" not in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("name", ["chunk-crc-field-flipped", "cut-short", "metadata-not-utf8"])
def test_allow_partial_analyses_up_to_the_damage_and_says_what_was_skipped(
        damaged, real_bag, tmp_path, name):
    bag = damaged[name]
    runs = _run_all({"fft": ["fft", str(bag), "--json", "--allow-partial"],
                     "pristine": ["replay", str(real_bag), "--rate", "0"],
                     "partial": ["replay", str(bag), "--rate", "0", "--allow-partial"]})
    proc, pristine, partial = runs["fft"], runs["pristine"], runs["partial"]
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "warning" in lines[0], proc.stderr
    warning = lines[0]
    assert str(bag) in warning and "last complete step" in warning, warning
    if name in ("chunk-crc-field-flipped", "cut-short"):
        assert "skipped from byte" in warning and "chunk(s)" in warning, warning
        assert "message(s)" in warning, warning
    result = json.loads(proc.stdout)
    assert result["windows"]                               # an analysis, not an empty shell
    # what is kept is exactly the verified part: replay publishes those messages, no more
    assert pristine.returncode == 0 and partial.returncode == 0, partial.stderr
    n_all = int(pristine.stdout.split()[1])
    n_kept = int(partial.stdout.split()[1])
    kept_in_warning = int(warning.split("kept the ")[1].split()[0])
    if name in ("chunk-crc-field-flipped", "cut-short"):
        assert 0 < n_kept < n_all
    else:
        assert n_kept == n_all
    # replay leaves /clock out (it publishes its own from the stamps)
    assert n_kept <= kept_in_warning


@pytest.mark.parametrize("name", [n for n, c in CORRUPTIONS.items() if c[2]])
def test_allow_partial_does_not_make_a_foreign_bag_analysable(damaged, name):
    proc = _run("fft", str(damaged[name]), "--allow-partial")
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode != 0 and len(lines) == 1 and "Traceback" not in proc.stderr
    assert "not a bag dct_sim can analyse" in lines[0]


def test_a_single_flipped_bit_anywhere_in_the_file_is_detected(real_bag, tmp_path):
    """Stratified over the whole file (chunks, their headers, message indexes outside every
    CRC, the summary, the footer): every flip is refused, none raises anything else."""
    import random

    from dct_sim.bags.reader import BagCorruptError
    from dct_sim.bags.verify import open_bag, verify_bag
    src = next(real_bag.glob("*.mcap"))
    data = src.read_bytes()
    bag = tmp_path / "flip"
    mcap = copy_bag(real_bag, bag)
    rng = random.Random(10)
    n = 24
    for i in range(n):
        off = rng.randrange(i * len(data) // n, (i + 1) * len(data) // n)
        damaged = bytearray(data)
        damaged[off] ^= 1 << rng.randrange(8)
        mcap.write_bytes(bytes(damaged))
        os.utime(mcap, ns=(i + 1, i + 1))           # a new file for open_bag's cache
        check = verify_bag(bag)
        assert not check.ok, f"flip at byte {off} not detected"
        with pytest.raises(BagCorruptError):
            open_bag(bag)
        try:
            reader = open_bag(bag, allow_partial=True, warn=lambda line: None)
            sum(1 for _ in reader.decoded())            # the verified part decodes
        except BagCorruptError:
            pass                                        # a flip that makes it look foreign
