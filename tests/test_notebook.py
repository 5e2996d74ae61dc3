"""docs/notebook.md, run as a notebook would: its Python cells in order, in one
namespace, in a fresh folder; what they print and build is checked."""

import contextlib
import io
import pathlib
import re

from matplotlib.figure import Figure

NOTEBOOK = pathlib.Path(__file__).resolve().parent.parent / "docs" / "notebook.md"


def test_the_notebook_runs_as_written(tmp_path, monkeypatch):
    cells = re.findall(r"^```python\n(.*?)^```\n", NOTEBOOK.read_text(), flags=re.M | re.S)
    assert len(cells) == 6
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for k, cell in enumerate(cells):
            exec(compile(cell, f"{NOTEBOOK.name} cell {k + 1}", "exec"), ns)
    text = out.getvalue()
    assert "(126,) (126, 3) (126, 3, 3)" in text
    assert re.search(r"^iteration 60/60 \[direct\]", text, flags=re.M)
    assert ns["result"].iterations == 60 and ns["result"].final_loss < 0.1
    model, rigid = ns["model_fig"], ns["rigid_fig"]
    assert rigid["load_position_rmse_m"] < 1e-6 < model["load_position_rmse_m"]  # what the page says
    assert ns["header"]["n"] == 3 and (tmp_path / "runs" / "notebook" / "model.json").exists()
    assert isinstance(ns["fig"], Figure) and isinstance(ns["fig2"], Figure)
    assert ns["fig"].axes[0].get_title() == "direct training on the paper's circle"
