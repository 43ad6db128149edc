"""docs/metrics.md names every key the commands write into metrics.json, and every spread says
it is a sample sd."""

from __future__ import annotations

import re

import numpy as np

from tests.helpers import ROOT

DOC = (ROOT / "docs" / "metrics.md").read_text()
NAMED = set(re.findall(r"`([A-Za-z0-9_.<>]+)`", DOC)) | set(re.findall(r'"([a-z0-9_]+)"', DOC))


def test_every_robot_metric_is_documented():
    from curio.robot.session import METRIC_KEYS

    assert [k for k in METRIC_KEYS if k not in NAMED] == []


def test_a_rooms_entry_and_a_surprise_summary_are_documented_and_label_their_spread():
    from curio.experiments import rooms
    from curio.experiments import surprise_metrics as sm

    entry = rooms.rooms_entry(np.array([1, 2, 4]), 0.1)
    assert [k for k in entry if k not in NAMED] == []
    assert entry["sd_ddof"] == 1 and entry["sd"] == np.std([1, 2, 4], ddof=1)
    summary = sm._summary([1.0, 2.0, np.nan])
    assert [k for k in summary if k not in NAMED] == []
    assert summary["ddof"] == 1 and summary["sd_over_seeds"] == np.std([1.0, 2.0], ddof=1)
