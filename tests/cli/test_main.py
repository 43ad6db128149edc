"""The `curio` command line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from curio import cli


def test_demo_writes_metrics_and_figure(tmp_path, capsys):
    from curio.experiments import known_answers

    metrics = known_answers.run(tmp_path, seeds=2, baird_steps=300, walk_steps=2000)
    out = capsys.readouterr().out
    assert "Baird" in out and "random walk" in out
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved == json.loads(json.dumps(metrics))
    assert saved["baird_gtd"]["sqrt_pbe_start"] == pytest.approx(8.2214, abs=1e-4)
    png = (tmp_path / "known_answers.png").read_bytes()
    assert png.startswith(b"\x89PNG")


def test_ctrl_c_ends_a_command_with_one_line(tmp_path, capsys, monkeypatch):
    from curio.experiments import known_answers, surprise

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(surprise, "run", interrupted)
    monkeypatch.setattr(known_answers, "run", interrupted)
    code = cli.main(["surprise", "--seeds", "1", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 130 and err[-1].startswith("curio surprise: interrupted; what was checkpointed")
    assert "--resume" in err[-1] and not any("Traceback" in line for line in err)
    assert cli.main(["known-answers", "--out", str(tmp_path / "k")]) == 130
    assert capsys.readouterr().err.strip() == "curio known-answers: interrupted"


def test_bad_arguments_say_what_is_allowed(capsys):
    with pytest.raises(SystemExit):
        cli.main(["known-answers", "--seeds", "0"])
    assert "expected a positive integer" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main([])
    assert cli.main(["surprise", "--config", "no/such/file.toml"]) == 2
    assert "cannot read the config" in capsys.readouterr().err


def test_core_import_stays_light():
    code = (
        "import sys, curio.core;"
        "heavy = [m for m in ('matplotlib', 'brax', 'cv2', 'serial', 'flax', 'optax', 'orbax')"
        " if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_version_is_the_package_version_and_the_distribution_reports_it(capsys):
    import importlib.metadata

    import curio

    with pytest.raises(SystemExit) as stop:
        cli.main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.split()[:2] == ["curio", curio.__version__]
    assert importlib.metadata.version("curio-robot") == curio.__version__  # pyproject reads it


@pytest.mark.parametrize("command", ["surprise", "known-answers", "rooms", "robot", "replay"])
def test_help_shows_the_defaults(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    expected = {
        "surprise": "(default: surprise_pen)",
        "known-answers": "(default: runs/known_answers)",
        "rooms": "(default: runs/rooms)",
        "robot": "(default: runs/robot)",
        "replay": "(default: 8192)",
    }[command]
    assert expected in text
