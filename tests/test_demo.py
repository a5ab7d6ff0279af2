"""End to end: `depal demo` renders the bundled demo layout, runs the default config, scores it
against the exact ground truth and records every stage."""

from __future__ import annotations

import re

from rerun.chunk import RrdReader

from framework.cli import main


def test_demo_recognises_every_item_and_writes_a_recording(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    rows = dict(re.findall(r"^\s+(\w+)\s+([\d.]+% \(\d+ / \d+\))", out, flags=re.M))
    # mixed cartons and two bottle packs 20 mm apart: all seven recognised, nothing else offered
    assert rows["all"] == "100.0% (7 / 7)", out
    assert rows["bottles"] == "100.0% (2 / 2)", out
    assert "false positives: 0, merges: 0, splits: 0" in out
    rec = tmp_path / "recordings" / "demo.rrd"
    paths = {str(p) for p in RrdReader(str(rec)).store().schema().component_columns()}
    assert any("segment" in p for p in paths) and any("pose" in p for p in paths)
    # a second run keeps the first recording and writes a time-stamped one
    assert main(["demo"]) == 0
    assert len(list((tmp_path / "recordings").glob("demo*.rrd"))) == 2
