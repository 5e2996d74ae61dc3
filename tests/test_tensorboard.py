"""Training metrics as TensorBoard event files (`udeslung.ude.tensorboard`, the
optional extra `tensorboard`, part of the test extra): written while training, read
back here record by record (TFRecord framing, `tensorboardX`'s `Event` protocol buffer)."""

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from _checks import TINY_TRAIN_CONFIG

from udeslung.cli import main


def read_scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of every event file under `folder`: tag → [(step, value)], in file order."""
    from tensorboardX.proto import event_pb2

    out: dict[str, list[tuple[int, float]]] = {}
    files = sorted(folder.glob("events.out.tfevents.*"))
    assert files, f"no event file in {folder}"
    for path in files:
        raw = path.read_bytes()
        at = 0
        while at < len(raw):
            (length,) = struct.unpack("<Q", raw[at:at + 8])
            data = raw[at + 12:at + 12 + length]  # after the length and its CRC
            at += 12 + length + 4  # and the data's CRC
            event = event_pb2.Event.FromString(data)
            for v in event.summary.value:
                out.setdefault(v.tag, []).append((event.step, v.simple_value))
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("tb")
    data = root / "circle.npz"
    argv = ["--quiet", "generate", "circle", "--duration", "0.3", "--dt", "0.05", "--out", str(data)]
    assert main(argv) == 0
    cfg = root / "train.toml"
    cfg.write_text(TINY_TRAIN_CONFIG.format(data=data, iterations=6))
    out = root / "run"
    assert main(["--quiet", "train", str(cfg), "--tensorboard", "--format", "png", "--out", str(out)]) == 0
    return out


def test_the_event_files_hold_the_loss_history(run):
    history = json.loads((run / "history.json").read_text())
    scalars = read_scalars(run / "tensorboard")
    steps, values = zip(*scalars["train/loss"], strict=True)
    assert list(steps) == [h["iteration"] for h in history]
    np.testing.assert_allclose(values, [h["loss"] for h in history], rtol=1e-6)  # float32 in the file
    assert "train/phase" not in scalars  # strings are left out


def test_without_the_extra_the_option_says_what_to_install(monkeypatch, tmp_path, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "tensorboardX"
                        else real(name, *a))
    cfg = tmp_path / "train.toml"
    cfg.write_text(TINY_TRAIN_CONFIG.format(data=tmp_path / "none.npz", iterations=1))
    rc = main(["--quiet", "train", str(cfg), "--tensorboard", "--out", str(tmp_path / "run")])
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "pip install 'udeslung[tensorboard]'" in line
    assert not (tmp_path / "run").exists()
