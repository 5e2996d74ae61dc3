"""The README says what is true: its quick start is the two commands CI runs, and its
Python example runs as written."""

import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def test_the_quick_start_is_two_commands_and_ci_runs_the_second():
    start = README[README.index("## Quick start"):README.index("\n## ", README.index("## Quick start") + 1)]
    commands = re.findall(r"```bash\n(.*?)\n```", start, flags=re.S)
    assert commands == ["pip install -e . && udeslung reproduce --quick",
                        "pip install -e '.[test]' && pytest"]
    assert commands[1] in (ROOT / ".ci" / "run").read_text()


def test_the_python_example_runs(tmp_path):
    (code,) = re.findall(r"```python\n(.*?)\n```", README, flags=re.S)
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.strip(), "the example prints the hover tensions"
