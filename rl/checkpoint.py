"""Checkpoints: written atomically, read with ``torch.load(weights_only=True)``, refused clearly when wrong.

A checkpoint holds only tensors, dicts, lists, strings and numbers, so that the safe loader reads it: the
config as its JSON text, both groups' modules and optimisers, the torch RNG state, the iteration count and
the metrics history (so a resumed run rewrites metrics.csv exactly). A file that is not a checkpoint,
is cut short, or was made for another configuration is refused with a message that says which (another
episode budget, not below what was trained, is not another configuration: it extends the run).
"""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from rl.config import TrainConfig, config_differences
from uavflight.atomic import write_bytes_atomic

FORMAT = "uavmec-checkpoint-v1"


class CheckpointError(ValueError):
    """A checkpoint cannot be used; the message says why."""


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """torch.save into memory, then an atomic replace of path."""
    buffer = io.BytesIO()
    torch.save({"format": FORMAT, **payload}, buffer)
    write_bytes_atomic(Path(path), buffer.getvalue())


def load_checkpoint(path: Path) -> dict[str, Any]:
    """The checkpoint's payload, read with weights_only=True; CheckpointError if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    _require_whole_archive(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        # torch's message here advises loading with weights_only=False: wrong for a file we did not write.
        raise CheckpointError(
            f"checkpoint {path}: holds objects other than tensors and plain values, which the safe loader refuses "
            "(a uavmec checkpoint holds none, so this is not one; it is not loaded unsafely)"
        ) from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError) as exc:
        raise CheckpointError(
            f"checkpoint {path}: corrupt: a zip archive whose contents do not read back as a torch checkpoint "
            f"({type(exc).__name__})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"checkpoint {path}: not a uavmec checkpoint (format {found!r}, expected {FORMAT!r})")
    for key in ("config_json", "iteration", "ue", "uav"):
        if key not in payload:
            raise CheckpointError(f"checkpoint {path}: incomplete, missing {key!r}")
    return payload


#: How every zip archive, and so every file torch.save writes, begins.
_ZIP_MAGIC = b"PK\x03\x04"


def _require_whole_archive(path: Path) -> None:
    """CheckpointError in our words for the files torch.load would fail on with its own (empty, not a zip
    archive, cut short); a whole archive passes."""
    try:
        size = path.stat().st_size
        with path.open("rb") as handle:
            head = handle.read(len(_ZIP_MAGIC))
    except OSError as exc:
        raise CheckpointError(f"checkpoint {path}: cannot read it ({exc.strerror})") from None
    if size == 0:
        raise CheckpointError(f"checkpoint {path}: the file is empty (0 bytes), not a checkpoint")
    if zipfile.is_zipfile(path):
        return
    if head == _ZIP_MAGIC:
        raise CheckpointError(
            f"checkpoint {path}: truncated: it begins as a torch checkpoint but its end is missing ({size} bytes; "
            "corrupt or cut short, e.g. copied while it was written)"
        )
    raise CheckpointError(
        f"checkpoint {path}: not a checkpoint: not the zip archive torch.save writes ({size} bytes of something else)"
    )


def checkpoint_config(payload: dict[str, Any], path: Path) -> TrainConfig:
    try:
        return TrainConfig.from_json(payload["config_json"], f"checkpoint {path}")
    except ValueError as exc:
        raise CheckpointError(f"checkpoint {path}: its config does not read back: {exc}") from None


def require_same_config(saved: TrainConfig, current: TrainConfig, path: Path, iteration: int) -> None:
    """Refuse to resume from a checkpoint made for another configuration, naming what differs.

    The one field that may differ is ``episodes``: resuming a finished (or interrupted) run with another
    budget trains it to that budget, and since nothing in a run depends on its total budget (iteration i's
    worlds come from (seed, i), the learning rate is constant) the result equals an uninterrupted run of
    that budget. A budget below what the checkpoint has already trained is refused.
    """
    diffs = [d for d in config_differences(saved, current) if not d.startswith("episodes:")]
    if diffs:
        listed = "; ".join(diffs[:8]) + ("; ..." if len(diffs) > 8 else "")
        raise CheckpointError(
            f"checkpoint {path} was made for another configuration (saved != now): {listed}. "
            "Resume with --out and --resume alone (they read the run's own config.json; a larger --episodes may "
            "go with them), or start a new --out."
        )
    if iteration > current.iterations:
        raise CheckpointError(
            f"checkpoint {path} has trained {iteration * current.n_envs} episodes, more than episodes = "
            f"{current.episodes}: resume with --episodes {iteration * current.n_envs} or more"
        )
