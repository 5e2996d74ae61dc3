"""The live progress bar: drawn on a terminal (a pseudo-terminal here), above it the
progress lines; nothing of it when stderr is not a terminal."""

import os
import sys

import pytest
from _checks import TINY_TRAIN_CONFIG

from benchmarks.terminal import on_a_terminal, render
from udeslung.cli import main


def _on_a_terminal(argv, env) -> str:
    """Run `udeslung ARGV` with stdout and stderr on a 120-column pseudo-terminal
    (`benchmarks.terminal.on_a_terminal`); all it wrote."""
    code, out = on_a_terminal([sys.executable, "-m", "udeslung", *argv], env, columns=120, rows=30,
                              timeout=300)
    assert code == 0, out.decode(errors="replace")
    return out.decode(errors="replace")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("bar")
    data = root / "circle.npz"
    assert main(["--quiet", "generate", "circle", "--duration", "0.3", "--dt", "0.05", "--out",
                 str(data)]) == 0
    cfg = root / "train.toml"
    cfg.write_text(TINY_TRAIN_CONFIG.format(data=data, iterations=6))
    env = {**os.environ, "UDESLUNG_CACHE": str(root / "cache"), "JAX_PLATFORMS": "cpu", "COLUMNS": "120"}
    return root, cfg, env


def test_training_draws_a_bar_with_rate_and_time_to_go_on_a_terminal(setup):
    root, cfg, env = setup
    text = _on_a_terminal(["train", str(cfg), "--format", "png", "--out", str(root / "run")], env)
    assert "training: 100%" in text and "6/6" in text, text
    assert "it/s" in text or "s/it" in text
    assert "iteration 6/6 [direct]" in text  # the progress lines are still there


def test_no_bar_off_a_terminal_or_under_quiet(setup, capsys):
    root, cfg, _ = setup
    assert main(["train", str(cfg), "--format", "png", "--out", str(root / "run2")]) == 0
    err = capsys.readouterr().err
    assert "it/s" not in err and "%|" not in err and "iteration 6/6" in err


# A study of three cheap steps: two scripts (their output relayed above the bar) and a
# record (the fixture's own, so that in this process it compiles nothing new).
PLAN = """
[[step]]
name = "hello"
run = ["python", "-c", "print('a line from the script')"]

[[step]]
name = "record"
run = ["generate", "circle", "--duration", "0.3", "--dt", "0.05", "--out", "{out}/c.npz"]

[[step]]
name = "bye"
run = ["python", "-c", "import sys; print('another line', file=sys.stderr)"]
"""


def _plan(root, name):
    plan = root / f"{name}.toml"
    plan.write_text(PLAN)
    return ["reproduce", "--jobs", "1", "--plan", str(plan), "--out", str(root / name)]


def test_reproduce_draws_a_bar_over_its_steps_naming_the_one_running(setup):
    root, _, env = setup
    text = _on_a_terminal(_plan(root, "study"), env)
    assert "reproduce: 100%" in text and "3/3" in text and "step=bye" in text, text
    assert "s/step" in text or "step/s" in text
    screen = render(text, columns=120)  # as the terminal shows it: the scripts' lines whole, above the bar
    assert "a line from the script" in screen and "another line" in screen, screen
    bars = [line for line in screen if line.startswith("reproduce:")]  # one, in its last state
    assert len(bars) == 1 and bars[0].startswith("reproduce: 100%|") and "3/3" in bars[0], screen
    assert "[2/3] record: ok in" in text  # the progress lines are still there
    assert "%|" not in (root / "study" / "report.md").read_text()


def test_no_reproduce_bar_under_quiet_or_off_a_terminal(setup, capsys):
    root, _, env = setup
    text = _on_a_terminal(["--quiet", *_plan(root, "quiet")], env)
    assert "%|" not in text and "step/s" not in text and "s/step" not in text, text
    assert main(_plan(root, "piped")) == 0
    err = capsys.readouterr().err
    assert "%|" not in err and "[3/3] bye: ok in" in err


def test_a_lumped_record_draws_a_bar_over_its_samples(setup):
    # a short record is one solve: the bar goes from 0 to all samples at once, its
    # postfix the simulated time reached (long records move it once per time segment)
    root, _, env = setup
    text = _on_a_terminal(["generate", "hover", "--cable-model", "lumped", "--cable-mass", "0.2",
                           "--duration", "0.3", "--dt", "0.05", "--out", str(root / "lumped.npz")], env)
    assert "simulating: 100%" in text and "7/7" in text and "t=0.3/0.3 s" in text, text
    assert "samples/s" in text or "s/samples" in text
    assert "wrote " in text and "closed loop" in text  # the progress lines are still there


def test_fly_draws_a_bar_over_its_flights(setup):
    root, _, env = setup
    text = _on_a_terminal(["fly", "--duration", "0.2", "--truth-beads", "2", "--beads", "1",
                           "--controllers", "massless,physics", "--format", "png", "--out",
                           str(root / "fly")], env)
    assert "fly: 100%" in text and "2/2" in text and "flown=physics" in text, text
    assert "flights/s" in text or "s/flights" in text
    assert "physics: load RMSE" in text  # the progress lines are still there
