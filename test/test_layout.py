"""The package's import arrows have no circle (issue 20 item 2): measured by
tools/import_graph.py from the source (ast, nothing imported), lazy imports included."""
from __future__ import annotations

import subprocess
import sys

from conftest import REPO


def test_no_import_circle_even_with_lazy_imports():
    p = subprocess.run([sys.executable, str(REPO / "tools" / "import_graph.py"), "--lazy"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.strip().endswith("0 import circles"), p.stdout


def test_the_tool_finds_a_circle(tmp_path, monkeypatch):
    sys.path.insert(0, str(REPO / "tools"))
    try:
        import import_graph
    finally:
        sys.path.pop(0)
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert import_graph.circles(graph) == [["a", "b", "c"]]
