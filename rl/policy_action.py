"""Which action a trained policy plays when it is evaluated, diagnosed or flown (``--action``).

A MAPPO policy is a distribution over the action boxes, and what its training curve measures is that
distribution sampled. Three ways to act with it:

``sample``    (the default) a draw of the policy, as in training, from a sampling stream seeded by the
              evaluation's seed (``rl.trainer.sampling_seed``): the same numbers run after run. MADDPG: its
              actor's actions plus the exploration noise it was trained with last.
``decision``  the deterministic decision (``rl.decision``): per UE the most probable UAV and the median rho;
              per UAV the median of every component except the heading, which is the mode of its density on
              the circle. MADDPG: its actor's actions.
``mean``      every component's mean (the Beta's alpha / (alpha + beta), the Gaussian's mean): the
              deterministic action of the paper's code and of this project before issue 17. MADDPG: its
              actor's actions.

Why sampling is the default: measured on the default b-MAPPO checkpoints (docs/results.md, "What a user
evaluates"), the mean action loses 0.31-0.40 of the UE reward the sampled policy earns (random is about 0.5
below it), and the decision recovers the UEs' part of that but not the UAVs': the learned UAV headings are
spread over the whole circle (resultant length 0.16-0.22), and the sampled UAVs' random walk keeps their
propulsion power near 116 W where every deterministic rule tried flies at 128-135 W (hover: 138 W). This
module imports no torch (missions.export reads it before it knows whether a checkpoint is flown).
"""

from __future__ import annotations

from enum import Enum


class PolicyAction(Enum):
    """How a trained policy acts (the module docstring)."""

    SAMPLE = "sample"
    DECISION = "decision"
    MEAN = "mean"


#: What rl.evaluate, rl.diagnose, missions.export, the trainer's summary.json and rl.experiments use unless told.
DEFAULT_ACTION = PolicyAction.SAMPLE
