"""`dct-sim report BAG --out FILE.html` on the bag of a real `dct-sim run`: the page parses,
references nothing outside itself, holds every figure as a valid PNG, its numbers are those of
`dct-sim summary BAG --json`, it says the run equals the monolithic reference, and Debian's
chromium (headless) renders every figure; a missing or corrupt bag gives one line.

Also: the Foxglove and PlotJuggler layouts in examples/ name only topics and fields that the
bag's schemas have."""
from __future__ import annotations

import base64
import io
import json
import os
import shutil
import struct
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import pytest

from cli_support import run_cli
from conftest import REPO, VENV_BIN, no_traceback

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")
H = 0.001                          # 200 lockstep steps, every event of the scenario happens
FIGURES = ["timeline.png", "fig06_sleeve_torque.png", "fig07_speeds_slip.png",
           "fig08_stick_slip.png", "fig12_relative_vibration.png", "fig13_spectra.png",
           "fig14_spectra_below_500hz.png"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DATA_PNG = "data:image/png;base64,"


class Page(HTMLParser):
    """Tags with their attributes, the summary cells, the embedded JSON, the visible text."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.cells: dict[str, object] = {}
        self.scripts: dict[str, str] = {}
        self._script: str | None = None
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if "data-key" in a:
            self.cells[a["data-key"]] = json.loads(a["data-value"])
        if tag == "script":
            self._script = a.get("id", "")
            self.scripts[self._script] = ""

    def handle_endtag(self, tag):
        if tag == "script":
            self._script = None

    def handle_data(self, data):
        if self._script is not None:
            self.scripts[self._script] += data
        else:
            self.text.append(data)


def parse(text: str) -> Page:
    page = Page()
    page.feed(text)
    page.close()
    return page


def leaves(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


@pytest.fixture(scope="module")
def bag(module_procs, tmp_path_factory):
    """The bag of a real `dct-sim run` (fast variant: exchange step 1 ms)."""
    d = tmp_path_factory.mktemp("reportbag")
    child = module_procs.start([DCT_SIM, "run", "--out", str(d / "bag"), "--quiet",
                                "--exchange-step", repr(H)], name="dct-sim-run")
    assert child.wait(240) == 0, child.describe()
    return d / "bag"


@pytest.fixture(scope="module")
def report(bag, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "sub" / "run.html"
    p = run_cli([DCT_SIM, "report", str(bag), "--out", str(out)], timeout=300)
    assert p.returncode == 0, p.stderr
    assert no_traceback([p.stdout, p.stderr])
    assert p.stdout.strip() == str(out)
    # progress lines on stderr for the slow parts
    assert f"dct-sim report: {bag}: verified" in p.stderr and "monolithic reference" in p.stderr
    return out


def test_page_parses_and_references_nothing_outside(report):
    text = report.read_text(encoding="utf-8")
    page = parse(text)
    assert text.startswith("<!DOCTYPE html>")
    for tag, attrs in page.tags:
        for name in ("src", "href", "srcset", "poster", "data", "action"):
            if name in attrs:
                value = attrs[name]
                assert value.startswith(("data:", "#")), (tag, name, value[:80])
        assert not (tag == "link"), attrs                       # no stylesheets, no fonts
        assert not (tag == "script" and "src" in attrs), attrs
        if tag == "script":
            assert attrs.get("type") == "application/json", attrs   # data only, no code
    outside_data = "".join(page.text) + "".join(a.get("style", "") for _, a in page.tags)
    for needle in ("http://", "https://", "url(", "@import", "//cdn"):
        assert needle not in outside_data, needle
    style = text[text.index("<style>"):text.index("</style>")]
    assert "url(" not in style and "@import" not in style and "@font-face" not in style
    ids = [a["id"] for t, a in page.tags if t == "section"]
    assert ids == ["summary", "timeline", "figures", "spectra", "completeness", "parameters",
                   "reference"]


def test_every_figure_is_a_valid_png(report):
    page = parse(report.read_text(encoding="utf-8"))
    figures = {a["id"]: [] for t, a in page.tags if t == "figure"}
    imgs = [a for t, a in page.tags if t == "img"]
    assert list(figures) == FIGURES and len(imgs) == len(FIGURES)
    for name, img in zip(FIGURES, imgs):
        assert img["src"].startswith(DATA_PNG), name
        png = base64.b64decode(img["src"][len(DATA_PNG):], validate=True)
        assert png[:8] == PNG_MAGIC and png[12:16] == b"IHDR", name
        width, height = struct.unpack(">II", png[16:24])
        assert width >= 600 and height >= 250, (name, width, height)
        assert len(png) > 15_000, (name, len(png))            # drawn, not an empty canvas
        from PIL import Image
        pixels = Image.open(io.BytesIO(png)).convert("RGB")
        assert len(pixels.getcolors(maxcolors=1 << 20) or range(1 << 20)) > 50, name


def test_numbers_equal_the_summary_json(report, bag):
    p = run_cli([DCT_SIM, "summary", str(bag), "--json"], timeout=120)
    assert p.returncode == 0, p.stderr
    expected = json.loads(p.stdout)
    page = parse(report.read_text(encoding="utf-8"))
    assert json.loads(page.scripts["dct-summary"]) == expected
    assert page.cells == leaves(expected)                  # every number, each exactly
    assert expected["events"]["lockup_s"] is not None


def test_report_says_the_run_equals_the_reference(report):
    page = parse(report.read_text(encoding="utf-8"))
    text = "".join(page.text)
    assert "Bit for bit: every field of every step equals the reference's." in text
    assert "Summary equal (wall time and TCU aside): yes" in text
    assert "Verified: every CRC, record, schema and count checks." in text
    assert "The run is whole" in text
    assert "+0.000000 ms" in text and "Fields that differ" not in text
    # the spectra's peaks are listed with their nearest mode
    assert "nearest" in text and "mode " in text
    assert "scenario.throttle" in text and "exchange step [s]" in text


def test_another_configuration_shows_the_differences(bag, tmp_path):
    """--config of another throttle: the page warns that the bag was not recorded with it,
    and the comparison lists the events and fields that differ (not bit for bit)."""
    config = tmp_path / "config"
    shutil.copytree(REPO / "config", config)
    scenario = config / "scenario_paper.yaml"
    text = scenario.read_text()
    assert "  throttle: 0.5 " in text
    scenario.write_text(text.replace("  throttle: 0.5 ", "  throttle: 0.8 "))
    out = tmp_path / "other.html"
    p = run_cli([DCT_SIM, "report", str(bag), "--out", str(out), "--config", str(scenario)],
                timeout=300)
    assert p.returncode == 0, p.stderr
    page = parse(out.read_text(encoding="utf-8"))
    text = "".join(page.text)
    assert "the bag's throttle 0.5 is not scenario.throttle 0.8" in text
    assert "The bag differs from the reference" in text and "Bit for bit" not in text
    assert "Summary equal (wall time and TCU aside): no" in text
    assert "Fields that differ" in text and "engine_torque_nm" in text
    assert page.cells == leaves(json.loads(page.scripts["dct-summary"]))   # still the bag's


def test_help_and_bad_bags(bag, tmp_path):
    p = run_cli([DCT_SIM, "report", "--help"], timeout=60)
    assert p.returncode == 0 and "--out" in p.stdout and "--config" in p.stdout
    corrupt = tmp_path / "corrupt"
    shutil.copytree(bag, corrupt)
    (mcap,) = corrupt.glob("*.mcap")
    data = bytearray(mcap.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(64)                   # zeros inside a chunk
    mcap.write_bytes(bytes(data))
    not_a_bag = tmp_path / "notabag"
    not_a_bag.mkdir()
    (not_a_bag / "x.mcap").write_text("hello")
    for path in (tmp_path / "missing", corrupt, not_a_bag):
        out = tmp_path / f"{path.name}.html"
        p = run_cli([DCT_SIM, "report", str(path), "--out", str(out)], timeout=120)
        err = [line for line in p.stderr.splitlines() if line.strip()]
        assert p.returncode != 0 and len(err) == 1, (path, p.stderr)
        assert err[0].startswith("dct-sim report: error: ") and str(path) in err[0], err
        assert no_traceback([p.stdout, p.stderr]) and not out.exists()
    p = run_cli([DCT_SIM, "report", str(bag), "--out", str(tmp_path)], timeout=60)
    assert p.returncode == 2 and "is a directory" in p.stderr


# ------------------------------------------------------------------------ a real browser
PROBE = """<script>
window.addEventListener("load", () => {
  const images = [...document.images].map(i => {
    const r = i.getBoundingClientRect();
    return {id: i.parentElement.id, complete: i.complete, w: i.naturalWidth, h: i.naturalHeight,
            x: r.left + window.scrollX, y: r.top + window.scrollY, rw: r.width, rh: r.height};
  });
  document.body.setAttribute("data-probe", JSON.stringify(
    {images: images, height: document.documentElement.scrollHeight}));
});
</script>"""


def chromium() -> str:
    exe = shutil.which("chromium")
    if exe is None:
        pytest.fail("Debian's chromium is not installed, so dct-sim report's page cannot be "
                    "checked in a browser: run ./setup.sh as root (its browser step installs it "
                    "with apt-get) or apt-get install chromium")
    return exe


def run_chromium(args: list[str], tmp: Path) -> str:
    """Headless chromium with a throw-away profile and no network off this machine (every
    request would go to a proxy on a closed loopback port; the page must need none)."""
    env = dict(os.environ, HOME=str(tmp), XDG_CONFIG_HOME=str(tmp / "cfg"),
               XDG_CACHE_HOME=str(tmp / "cache"))
    argv = [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-extensions", "--disable-default-apps", "--no-default-browser-check",
            "--disable-breakpad", "--disable-dev-shm-usage", "--hide-scrollbars",
            "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
            "--force-device-scale-factor=1", f"--user-data-dir={tmp / 'profile'}", *args]
    p = run_cli(argv, timeout=180, env=env)
    assert p.returncode == 0, f"chromium exited {p.returncode}: {p.stderr[-2000:]}"
    return p.stdout


def test_every_figure_renders_in_headless_chromium(report, tmp_path):
    from PIL import Image, ImageStat
    probed = tmp_path / "probed.html"
    text = report.read_text(encoding="utf-8")
    probed.write_text(text.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    dom = run_chromium(["--virtual-time-budget=15000", "--window-size=1280,1000", "--dump-dom",
                        probed.as_uri()], tmp_path)
    probe = next(a["data-probe"] for t, a in parse(dom).tags if t == "body")
    probe = json.loads(probe)
    assert [i["id"] for i in probe["images"]] == FIGURES
    for img in probe["images"]:
        assert img["complete"] and img["w"] > 0 and img["h"] > 0, img   # not a broken image
        assert img["rw"] > 300 and img["rh"] > 100, img                 # laid out, visible
    # the whole page in one screenshot: each figure's area is drawn, not blank
    height = min(int(probe["height"]) + 10, 30_000)
    shot = tmp_path / "page.png"
    run_chromium([f"--screenshot={shot}", f"--window-size=1280,{height}", report.as_uri()],
                 tmp_path)
    image = Image.open(shot).convert("L")
    assert image.size[0] == 1280 and image.size[1] >= probe["height"] * 0.9, image.size
    assert ImageStat.Stat(image).stddev[0] > 10, "the screenshot is blank"
    for img in probe["images"]:
        box = tuple(int(v) for v in (img["x"], img["y"], img["x"] + img["rw"],
                                     img["y"] + img["rh"]))
        area = image.crop(box)
        stat = ImageStat.Stat(area)
        dark = sum(area.histogram()[:200]) / (area.size[0] * area.size[1])
        assert stat.stddev[0] > 15 and dark > 0.01, (img["id"], stat.stddev, dark)


# ------------------------------------------------------------------------ layouts
def bag_fields(bag: Path) -> dict[str, object]:
    """topic -> its first decoded message, read back with the mcap library."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    first: dict[str, object] = {}
    (mcap,) = bag.glob("*.mcap")
    with open(mcap, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            first.setdefault(channel.topic, decoded)
    return first


def has_path(msg, fields: list[str]) -> bool:
    for name in fields:
        if not hasattr(msg, name):
            return False
        msg = getattr(msg, name)
    return isinstance(msg, (int, float, bool))


def foxglove_paths(layout: dict) -> tuple[list[str], list[str]]:
    plots, topics = [], []
    for panel, config in layout["configById"].items():
        if panel.startswith("Plot!"):
            plots += [p["value"] for p in config["paths"]]
        elif "topicPath" in config:
            topics.append(config["topicPath"])
    return plots, topics


def split_path(path: str, topics, sep: str) -> tuple[str, list[str]]:
    """(topic, fields) of ``/a/b.x.y`` (sep ".") or ``/a/b/x/y`` (sep "/")."""
    topic = max((t for t in topics if path.startswith(t + sep)), key=len, default=None)
    assert topic is not None, f"{path}: no recorded topic"
    return topic, path[len(topic) + 1:].split(sep)


def check_layout_paths(paths: list[str], first: dict, sep: str) -> None:
    for path in paths:
        topic, fields = split_path(path, first, sep)
        assert has_path(first[topic], fields), f"{path}: {topic} has no numeric field {fields}"


def test_layouts_name_fields_of_the_bag(bag):
    first = bag_fields(bag)
    layout = json.loads((REPO / "examples" / "foxglove_layout.json").read_text())
    plots, topics = foxglove_paths(layout)
    check_layout_paths(plots, first, ".")
    assert all(t in first for t in topics), topics
    for wanted in ("/dct/plant/state.engine_speed_rad_s", "/dct/engine/output.torque_nm",
                   "/dct/plant/state.sleeve_position_m", "/dct/plant/state.sleeve_force_n",
                   "/dct/actuator/output.chamber1_pressure_pa",
                   "/dct/actuator/output.chamber2_pressure_pa",
                   "/dct/plant/state.slip_speed_rad_s", "/dct/plant/state.phase"):
        assert wanted in plots, wanted
    curves = [c.get("name") for c in ET.parse(REPO / "examples" / "plotjuggler_layout.xml")
              .getroot().iter("curve")]
    assert sorted(curves) == sorted(p.replace(".", "/") for p in plots)   # the same plots
    check_layout_paths(curves, first, "/")
