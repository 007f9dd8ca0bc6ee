"""The HTML of ``dct-sim report`` (:mod:`dct_sim.analysis.report`): one file, nothing outside it.

Every number of the engagement summary is in a cell with ``data-key`` (its path in the JSON
of ``dct-sim summary --json``, dots between levels) and ``data-value`` (its JSON), so a
program can read the page; the whole summary is also in ``<script type="application/json"
id="dct-summary">``. Every text from the bag or the configuration is escaped.
"""
from __future__ import annotations

import html
import json
from typing import Any

import base64
from typing import TYPE_CHECKING

if TYPE_CHECKING:                     # the data it renders (which imports this module)
    from dct_sim.analysis.report import Report

FIGURE_CAPTIONS = {
    "fig06_sleeve_torque.png": "Figs. 6 / 9: sleeve displacement and synchroniser torque",
    "fig07_speeds_slip.png": "Figs. 7 / 10: hub (gear2) and sleeve (sync2) speeds, slip speed",
    "fig08_stick_slip.png": "Figs. 8 / 11: stick-slip at the end of speed synchronisation",
    "fig12_relative_vibration.png": "Fig. 12: sleeve relative vibration, sync and indexing windows",
    "fig13_spectra.png": "Fig. 13: spectra of the relative vibration, peaks and eigen-modes marked",
    "fig14_spectra_below_500hz.png": "Fig. 14: spectra below 500 Hz, firing orders marked",
}
TIMELINE_PNG = "timeline.png"


def png_data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")

STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
td, th { border: 1px solid #ddd; padding: 0.2em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-family: monospace; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.85em; color: #555; } code { background: #f5f5f5; }
.ok { color: #1a7f37; font-weight: bold; } .bad { color: #b42318; font-weight: bold; }
.warn { background: #fff4e5; border-left: 4px solid #f79009; padding: 0.4em 0.8em; }
nav a { margin-right: 1em; }
"""
SECTIONS = (("summary", "Engagement summary"), ("timeline", "Events timeline"),
            ("figures", "Figures 6-14"), ("spectra", "Spectra and peaks"),
            ("completeness", "Bag completeness"), ("parameters", "Run parameters"),
            ("reference", "Comparison with the monolithic reference"))


def esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def ms(t_s: float | None) -> str:
    return "never" if t_s is None else f"{t_s * 1e3:.3f} ms"


def fmt(key: str, value: Any) -> str:
    """A summary value as shown (the exact value is in data-value)."""
    if value is None:
        return "never" if key.startswith("events.") else "not recorded"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return esc(", ".join(value) if isinstance(value, list) else value)
    if key.startswith("events.") or key == "sim_time_s":
        return ms(value)
    if key == "exchange_step_s":
        return f"{value:g} s"
    if key == "wall_time_s":
        return f"{value:.2f} s"
    unit = " Nm" if key.endswith("_nm") else " N" if key.endswith("_n") else ""
    return f"{value:.6g}{unit}"


def table(header: list[str], rows: list[list[str]]) -> str:
    """Cells are HTML already (escape text with :func:`esc`)."""
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "".join("<tr>" + "".join(c if c.startswith("<td") else f"<td>{c}</td>" for c in r)
                   + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def data_cell(key: str, value: Any) -> str:
    return (f'<td class="num" data-key="{esc(key)}" data-value="{esc(json.dumps(value))}">'
            f"{fmt(key, value)}</td>")


def leaves(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for key, value in d.items():
        path = f"{prefix}{key}"
        out += leaves(value, path + ".") if isinstance(value, dict) else [(path, value)]
    return out


def summary_section(r: Report) -> str:
    rows = [[f"<code>{esc(k)}</code>", data_cell(k, v)] for k, v in leaves(r.summary)]
    state = ('<p class="ok">The bag holds the whole run.</p>' if r.bag_summary.complete else
             '<p class="warn">INCOMPLETE: ' + esc("; ".join(r.bag_summary.problems)) + "</p>")
    blob = json.dumps(r.summary).replace("</", "<\\/")
    return (f"<p>Run {r.bag_summary.run_id}, {r.bag_summary.steps} steps, TCU "
            f"{esc(r.bag_summary.tcu)}. The numbers of <code>dct-sim summary {esc(r.bag)} "
            f"--json</code>.</p>{state}" + table(["key", "value"], rows)
            + f'<script type="application/json" id="dct-summary">{blob}</script>')


def figure(name: str, png: bytes, caption: str, command: str) -> str:
    return (f'<figure id="{esc(name)}"><img src="{png_data_uri(png)}" alt="{esc(caption)}">'
            f"<figcaption><b>{esc(name)}</b>: {esc(caption)}. <code>{esc(command)}</code>"
            "</figcaption></figure>")


def timeline_section(r: Report) -> str:
    events = sorted(((t, k) for k, t in r.summary["events"].items() if t is not None))
    never = [k for k, t in r.summary["events"].items() if t is None]
    rows = [[ms(t), f"<code>{esc(k)}</code>"] for t, k in events]
    rows += [["never", f"<code>{esc(k)}</code>"] for k in never]
    phase_rows = [[ms(t), esc(name)] for t, name in r.phases]
    return (figure(TIMELINE_PNG, r.figures[TIMELINE_PNG], "phases and events over simulated "
                   "time", f"dct-sim report {r.bag} --out FILE.html")
            + "<h3>Events</h3>" + table(["time", "event"], rows)
            + "<h3>Phase changes</h3>" + table(["time", "phase entered"], phase_rows))


def figures_section(r: Report) -> str:
    command = f"dct-sim plot {r.bag} --out DIR"
    return "".join(figure(name, r.figures[name], FIGURE_CAPTIONS.get(name, name), command)
                   for name in r.figures if name != TIMELINE_PNG)


def spectra_section(r: Report) -> str:
    res = r.fft
    parts = [f"<p>{esc(res['quantity'])} [{esc(res['amplitude_unit'])}]; modes: "
             f"{esc(res['modes_source'])}; orders: {esc(res.get('orders') or 'not matched')}. "
             f"<code>dct-sim fft {esc(r.bag)} --json</code></p>"]
    for name, w in res["windows"].items():
        parts.append(f"<h3>{esc(name)} window</h3>")
        if "error" in w:
            parts.append(f"<p class=\"warn\">{esc(w['error'])}</p>")
            continue
        parts.append(f"<p>{ms(w['start_s'])} to {ms(w['end_s'])}, {w['samples']} samples at "
                     f"{w['sample_rate_hz']:g} Hz, resolution {w['resolution_hz']:.2f} Hz, "
                     f"rms {w['rms']:.4g} {esc(res['amplitude_unit'])}"
                     + (f"; {esc(w['note'])}" if w.get("note") else "") + "</p>")
        rows = []
        for p in w["peaks"]:
            n = p["nearest"] or {}
            rows.append([f"{p['freq_hz']:.1f}", f"{p['amplitude']:.4g}",
                         esc(n.get("name", "-")), esc(n.get("kind", "")),
                         f"{n['freq_hz']:.1f}" if n else "", f"{n['offset_hz']:+.1f}" if n else "",
                         "yes" if n.get("within_resolution") else "no"])
        parts.append(table(["peak [Hz]", f"amplitude [{esc(res['amplitude_unit'])}]", "nearest",
                            "kind", "its frequency [Hz]", "offset [Hz]", "within resolution"],
                           rows))
    return "".join(parts)


def completeness_section(r: Report) -> str:
    c = r.completeness
    verdict = ('<p class="ok">Verified: every CRC, record, schema and count checks.</p>'
               if c["verified"] else '<p class="bad">Damaged or foreign: '
               + esc("; ".join(c["problems"])) + "</p>")
    run = ('<p class="ok">The run is whole (it ended DONE, no step lacks a message).</p>'
           if c["run_complete"] else '<p class="warn">The run is not whole: '
           + esc("; ".join(c["run_problems"])) + "</p>")
    last = c["last_complete_step"]
    files = [[esc(f["name"]), str(f["size_bytes"]), "yes" if f["complete"] else "no",
              f"{f['chunks_ok']} / {f['chunks_total']}", f"{f['messages_ok']} / "
              f"{f['messages_total']}", esc(f["damage"] or "none")] for f in c["files"]]
    topics = [[f"<code>{esc(n)}</code>", esc(t), str(k)] for n, t, k in c["topics"]]
    custom = [[f"<code>{esc(k)}</code>", esc(v)] for k, v in c["custom_data"].items()]
    return (verdict + run
            + (f"<p>Last complete step: {last['step']} of run {last['run_id']}"
               + (f" at {ms(last['time_s'])}" if last["time_s"] is not None else "") + "</p>"
               if last else "<p>No complete step.</p>")
            + (f"<p class=\"warn\">metadata.yaml: {esc(c['metadata_problem'])}</p>"
               if c["metadata_problem"] else "")
            + table(["file", "bytes", "footer read", "chunks verified", "messages verified",
                     "first damage"], files)
            + "<h3>Topics (metadata.yaml)</h3>" + table(["topic", "type", "messages"], topics)
            + "<h3>metadata.yaml custom_data</h3>" + table(["key", "value"], custom))


def parameters_section(r: Report) -> str:
    recorded = [[esc(k), esc("not recorded" if v is None else v)] for k, v in r.recorded.items()]
    warnings = "".join(f'<p class="warn">{esc(w)}</p>' for w in r.config_warnings)
    config = [[f"<code>{esc(k)}</code>", esc(v)] for k, v in r.config.items()]
    return ("<h3>Recorded in the bag</h3>" + table(["parameter", "value"], recorded) + warnings
            + f"<h3>Configuration of the reference: {esc(r.config_source)}</h3>"
            "<p>The bag does not record the configuration file; this is the one the reference "
            "below ran with (<code>--config</code>, default the paper's scenario).</p>"
            + table(["key", "value"], config))


def reference_section(r: Report) -> str:
    c = r.comparison
    if c["bit_for_bit"]:
        verdict = ('<p class="ok">Bit for bit: every field of every step equals the '
                   "reference's.</p>")
    elif not c["differing_fields"]:
        verdict = (f'<p class="warn">Bit for bit over the {c["steps_compared"]} steps the bag '
                   f'holds, but the reference has {c["steps_reference"]} steps.</p>')
    else:
        verdict = '<p class="bad">The bag differs from the reference (below).</p>'
    events = [[f"<code>{esc(e['event'])}</code>", ms(e["bag_s"]), ms(e["reference_s"]),
               "-" if e["diff_s"] is None else f"{e['diff_s'] * 1e3:+.6f} ms"]
              for e in c["events"]]
    peaks = [[f"<code>{esc(p['key'])}</code>", f"{p['bag']:.6g}", f"{p['reference']:.6g}",
              f"{p['diff']:+.3g}"] for p in c["peaks"]]
    fields = [[f"<code>{esc(d['field'])}</code>", str(d["first_step"]),
               f"{d['max_abs_diff']:.3g}"] for d in c["differing_fields"][:30]]
    return (f"<p><code>dct_sim.cosim.simulate</code> at the bag's engine model "
            f"({esc(c['engine'])}) and exchange step ({c['exchange_step_s']:g} s), "
            f"{c['reference_wall_s']:.2f} s wall: {c['steps_reference']} steps, the bag "
            f"{c['steps_bag']}; {c['fields_compared']} fields of {c['steps_compared']} steps "
            f"compared. Summary equal (wall time and TCU aside): "
            f"{'yes' if c['same_summary'] else 'no'}.</p>" + verdict
            + "<h3>Event times</h3>" + table(["event", "bag", "reference", "bag - reference"],
                                             events)
            + "<h3>Peaks</h3>" + table(["quantity", "bag", "reference", "difference"], peaks)
            + ("<h3>Fields that differ</h3>" + table(["field", "first step", "max |diff|"],
                                                     fields) if fields else ""))


def render(r: Report) -> str:
    bodies = {"summary": summary_section, "timeline": timeline_section,
              "figures": figures_section, "spectra": spectra_section,
              "completeness": completeness_section, "parameters": parameters_section,
              "reference": reference_section}
    nav = "".join(f'<a href="#{sid}">{esc(title)}</a>' for sid, title in SECTIONS)
    sections = "".join(f'<section id="{sid}"><h2>{esc(title)}</h2>{bodies[sid](r)}</section>'
                       for sid, title in SECTIONS)
    title = f"dct_sim report: {r.bag}"
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>{esc(title)}</title><style>{STYLE}</style></head><body>"
            f"<h1>{esc(title)}</h1><p>{esc(r.summary['engine'])} engine, "
            f"{ms(r.summary['sim_time_s'])} simulated. Made by <code>dct-sim report "
            f"{esc(r.bag)} --out FILE.html</code>.</p><nav>{nav}</nav>{sections}"
            "</body></html>\n")
