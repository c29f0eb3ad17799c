"""The replay buffer of the off-policy learner (rl.maddpg): whole episodes, float32, in a ring over episodes.

Every episode of the environment is exactly N slots long and all B worlds of a batch end together, so the
buffer stores episodes as rows of N slots: field ``f`` is a tensor (capacity, N, *shape). A transition is
one world-slot (episode e, slot t); its successor is (e, t + 1), the next slot of the same world, so no
next-observation is stored twice, and the episode's last slot (t = N - 1) is its terminal (``done``: the
slot index n / N is in the global state, as rl.gae says, so nothing is bootstrapped past it). An
iteration writes B whole episodes into the B oldest rows (``begin`` .. ``store`` per slot .. ``end``);
only whole episodes count as stored, so a sample never sees a row that is being rewritten, and every
stored transition's successor is the one the environment produced. ``state_dict`` holds the stored rows
and the ring's position, so a resumed run samples exactly what the uninterrupted one would.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch


@dataclass(frozen=True)
class ReplayBatch:
    """Sampled transitions: each field (batch, *shape) at the sampled slots and at their successors, and
    done (batch,) 1.0 where the slot is its episode's last (its successor is then the slot itself, unused)."""

    now: dict[str, torch.Tensor]
    next: dict[str, torch.Tensor]
    done: torch.Tensor
    episode: torch.Tensor
    slot: torch.Tensor


class ReplayBuffer:
    """A ring of `capacity` episodes of `slots` slots; fields: name -> shape of one world-slot's entry."""

    def __init__(self, capacity: int, slots: int, fields: dict[str, tuple[int, ...]]) -> None:
        for name, value in (("capacity", capacity), ("slots", slots)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ReplayBuffer.{name} = {value!r}: must be a whole number >= 1")
        self.capacity, self.slots = capacity, slots
        self.shapes = {name: tuple(shape) for name, shape in fields.items()}
        self.data = {name: torch.zeros((capacity, slots, *shape)) for name, shape in self.shapes.items()}
        self.episodes_written = 0  # whole episodes ever stored; the ring's next row is this mod capacity
        self._writing: torch.Tensor | None = None

    @property
    def stored_episodes(self) -> int:
        return min(self.episodes_written, self.capacity)

    def __len__(self) -> int:
        """Transitions (world-slots) that can be sampled."""
        return self.stored_episodes * self.slots

    @property
    def nbytes(self) -> int:
        return sum(t.element_size() * t.numel() for t in self.data.values())

    def begin(self, worlds: int) -> None:
        """Start writing one episode in each of `worlds` worlds, over the oldest rows."""
        if worlds > self.capacity:
            raise ValueError(f"{worlds} episodes at once do not fit a replay buffer of {self.capacity} episodes")
        if self._writing is not None:
            raise RuntimeError("ReplayBuffer.begin: the episodes begun before were not ended")
        # Nothing is sampled (nor saved) until end(): the rows being rewritten are never read half-written.
        self._writing = (self.episodes_written + torch.arange(worlds)) % self.capacity

    def store(self, slot: int, **values: torch.Tensor) -> None:
        """Slot `slot` of the episodes begun: every field, each (worlds, *shape)."""
        if self._writing is None:
            raise RuntimeError("ReplayBuffer.store: call begin() first")
        if set(values) != set(self.data):
            raise ValueError(f"ReplayBuffer.store needs the fields {sorted(self.data)}, got {sorted(values)}")
        for name, value in values.items():
            self.data[name][self._writing, slot] = value

    def end(self) -> None:
        """The episodes begun are whole: they join the sampled range."""
        if self._writing is None:
            raise RuntimeError("ReplayBuffer.end: call begin() first")
        self.episodes_written += len(self._writing)
        self._writing = None

    def sample(self, batch: int) -> ReplayBatch:
        """`batch` transitions drawn uniformly (with replacement, torch's global RNG) from the stored ones."""
        if self._writing is not None:
            raise RuntimeError("ReplayBuffer.sample: episodes are being written (end() first)")
        if len(self) == 0:
            raise RuntimeError("ReplayBuffer.sample: the buffer is empty")
        flat = torch.randint(len(self), (batch,))
        # The stored episodes are the rows 0 .. stored - 1 (the ring only reuses rows once it is full).
        episode, slot = flat // self.slots, flat % self.slots
        done = slot == self.slots - 1
        following = torch.where(done, slot, slot + 1)
        now = {name: t[episode, slot] for name, t in self.data.items()}
        nxt = {name: t[episode, following] for name, t in self.data.items()}
        return ReplayBatch(now, nxt, done.float(), episode, slot)

    # -- checkpoints -----------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """The stored rows (copies of just those, so a part-filled buffer's checkpoint is that much smaller)."""
        if self._writing is not None:
            raise RuntimeError("ReplayBuffer.state_dict: episodes are being written (end() first)")
        rows = self.stored_episodes
        data = {name: t if rows == self.capacity else t[:rows].clone() for name, t in self.data.items()}
        return {"episodes_written": self.episodes_written, "capacity": self.capacity, "slots": self.slots, **data}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore state_dict's output; ValueError naming what does not fit this buffer."""
        for key, mine in (("capacity", self.capacity), ("slots", self.slots)):
            if int(state.get(key, -1)) != mine:
                raise ValueError(f"replay buffer: {key} {state.get(key)!r} != {mine}")
        written = int(state["episodes_written"])
        rows = min(written, self.capacity)
        for name, t in self.data.items():
            saved = state.get(name)
            if not isinstance(saved, torch.Tensor) or tuple(saved.shape) != (rows, *t.shape[1:]):
                shape = None if not isinstance(saved, torch.Tensor) else tuple(saved.shape)
                raise ValueError(f"replay buffer: field {name!r} has shape {shape}, expected {(rows, *t.shape[1:])}")
        for name, t in self.data.items():
            t[:rows] = state[name]
            t[rows:] = 0.0
        self.episodes_written = written
        self._writing = None
