"""Training metrics as TensorBoard event files (the optional extra `tensorboard`:
`pip install 'udeslung[tensorboard]'`, which brings tensorboardX).

The run folder stays the source of truth (`history.json`, `history.csv`); the event
files are a view of the same numbers for TensorBoard (`tensorboard --logdir RUN_DIR`).
"""

import math

from ..errors import ConfigError

__all__ = ["TensorBoardLog"]


class TensorBoardLog:
    """`Trainer(..., on_iteration=TensorBoardLog(folder))`: every number of every
    iteration's history entry (`loss`, `selection`, `stage`, `horizon_s`, ...) as a
    scalar `train/KEY` at step = the iteration, in event files under `folder`. Strings
    and non-finite numbers are left out. `close()` flushes and closes the files (also
    on `with`). A resumed run appends a new event file; TensorBoard shows the steps of
    both."""

    def __init__(self, folder: str):
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            raise ConfigError("tensorboard: needs the optional extra tensorboard (pip install "
                              "'udeslung[tensorboard]', which brings tensorboardX)",
                              field="tensorboard") from None
        self.folder = folder
        self._writer = SummaryWriter(folder)

    def __call__(self, entry: dict) -> None:
        step = int(entry["iteration"])
        for key, value in entry.items():
            if key == "iteration" or isinstance(value, bool) or not isinstance(value, int | float):
                continue
            if math.isfinite(value):
                self._writer.add_scalar(f"train/{key}", float(value), step)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
