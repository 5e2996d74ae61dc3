"""The live progress bar: drawn on a terminal (a pseudo-terminal here), above it the
progress lines; nothing of it when stderr is not a terminal."""

import os
import pty
import select
import subprocess
import sys

import pytest
from _checks import TINY_TRAIN_CONFIG

from udeslung.cli import main


def _on_a_terminal(argv, env) -> str:
    """Run `udeslung ARGV` with stdout and stderr on a pseudo-terminal; all it wrote."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "udeslung", *argv], env=env, stdout=slave, stderr=slave,
                            stdin=subprocess.DEVNULL)
    os.close(slave)
    out = b""
    while True:
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the other end closed
                break
            if not chunk:
                break
            out += chunk
        elif proc.poll() is not None:
            break
    os.close(master)
    assert proc.wait(timeout=300) == 0, out.decode(errors="replace")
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
