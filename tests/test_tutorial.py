"""docs/tutorial.md, run as written: its files are written from its code blocks (each
named in the sentence before it), its shell commands run in order in one shell, in a
fresh folder, and what it says the commands print and write is checked.

Two departures, so that the test takes a minute rather than the tutorial's five: the
training command runs 3 direct and 3 UDE iterations (`--iterations 3 --set
training.direct_iterations=3`, the tutorial's own first-try variant, which is then not
run a second time), and `pip install -e .` is skipped (the suite runs installed)."""

import json
import os
import pathlib
import re
import shlex
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
TUTORIAL = ROOT / "docs" / "tutorial.md"
FULL_TRAIN = "udeslung train my_ude.toml --out runs/my_ude"
TRY_TRAIN = "udeslung train my_ude.toml --out runs/try --iterations 3 --set training.direct_iterations=3"


def blocks(text: str) -> list[tuple[str, str, str]]:
    """`(language, body, name)` of every fenced block; `name` is the last backticked file
    name (`x.py`, `x.toml`) in the prose since the previous block."""
    out, prose = [], ""
    for part in re.split(r"(^```\w*\n.*?^```\n)", text, flags=re.M | re.S):
        m = re.match(r"^```(\w*)\n(.*?)^```\n", part, flags=re.M | re.S)
        if m is None:
            prose = part
            continue
        names = re.findall(r"`([\w.-]+\.(?:py|toml))`", prose)
        out.append((m.group(1), m.group(2), names[-1] if names else ""))
    return out


def test_the_tutorial_names_every_file_it_writes():
    files = [(lang, name) for lang, _, name in blocks(TUTORIAL.read_text()) if lang in ("python", "toml")]
    assert files == [("python", "to_csv.py"), ("toml", "params.toml"), ("toml", "my_ude.toml")]
    shell = [body for lang, body, _ in blocks(TUTORIAL.read_text()) if lang == "bash"]
    assert any(FULL_TRAIN in b for b in shell) and any(TRY_TRAIN in b for b in shell)


@pytest.mark.slow
def test_the_tutorial_runs_as_written(tmp_path):
    script = ["set -euo pipefail", f'udeslung() {{ {shlex.quote(sys.executable)} -m udeslung "$@"; }}',
              f'python() {{ {shlex.quote(sys.executable)} "$@"; }}']
    for lang, body, name in blocks(TUTORIAL.read_text()):
        if lang in ("python", "toml"):
            # files are written where the shell is at that point of the tutorial (inside tutorial/)
            script.append(f"cat > {shlex.quote(name)} <<'UDESLUNG_EOF'\n{body}UDESLUNG_EOF")
        elif lang == "bash":
            for line in body.splitlines():
                if line.startswith("pip install") or line.strip() == TRY_TRAIN:
                    continue
                if line.strip() == FULL_TRAIN:
                    line = TRY_TRAIN.replace("runs/try", "runs/my_ude")
                script.append(f"echo '+ {line}' >&2\n{line}")
    env = dict(os.environ, MPLBACKEND="Agg")
    run = subprocess.run(["bash", "-c", "\n".join(script)], cwd=tmp_path, capture_output=True, text=True,
                         env=env, timeout=900)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]
    here = tmp_path / "tutorial"

    assert "wrote data/flight.npz (126 samples, 2.5 s, n=3, tensions: yes)" in log
    run_dir = here / "runs" / "my_ude"
    for f in ("config.json", "model.json", "model.eqx", "checkpoint.ckpt", "history.json", "metrics.json"):
        assert (run_dir / f).is_file(), f
    for fig in ("loss", "rollout", "error", "relative", "scene"):
        for ext in ("png", "pdf"):
            assert (run_dir / f"{fig}.{ext}").is_file(), f"{fig}.{ext}"
    assert list(run_dir.glob("figure8_rollout.png")) and list(run_dir.glob("figure8_error.png"))
    assert list(run_dir.glob("figure8_baselines.png"))  # the evaluation asked for --baseline elastic

    metrics = json.loads((run_dir / "metrics.json").read_text())
    table = TUTORIAL.read_text().split("## 7. Reading `metrics.json`")[1]
    keys = {k for row in re.findall(r"^\| (`.*?) \|", table, flags=re.M) for k in re.findall(r"`(\w+)`", row)}
    assert keys <= set(metrics), sorted(keys - set(metrics))
    assert metrics["iterations"] == 6 and metrics["failed_windows"] == []
    evaluation = json.loads((run_dir / "figure8.json").read_text())
    assert {"horizon_s", "inputs", "solver", "baseline"} <= set(evaluation)
    assert evaluation["horizon_s"] == 0.5
