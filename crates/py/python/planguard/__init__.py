"""planguard: failure-aware robot plans learned from a few demonstrations.

Load a plan that ``planguard learn`` wrote, and ask its Detectors whether an action of your
robot succeeded::

    import numpy as np
    import planguard

    plan = planguard.FailureAwarePlan.load("plans/ours-5")
    states = np.load("pick_states.npy")            # (steps, len(plan.features))
    success, p = plan.detector("pick").check(states)

Also: ``plan.monitor()`` for a live stream (start / push / end, with online alarms),
``ActionModel`` to segment a sequence into actions, ``Dmp`` to fit and roll out a movement
primitive, and ``Dataset`` to read a planguard dataset as numpy arrays (or pandas, with
``episodes_frame``). Every error is a ``PlanguardError`` with the Rust message.
"""

from ._planguard import (  # noqa: F401
    ActionModel,
    Dataset,
    Detector,
    Dmp,
    FailureAwarePlan,
    Monitor,
    PlanguardError,
    __version__,
)

__all__ = [
    "ActionModel",
    "Dataset",
    "Detector",
    "Dmp",
    "FailureAwarePlan",
    "Monitor",
    "PlanguardError",
    "episodes_frame",
    "__version__",
]


def episodes_frame(dataset):
    """All steps of a ``Dataset`` as one pandas DataFrame (needs pandas).

    One row per step: ``episode_index``, ``frame_index``, ``timestamp``, one column per state
    feature and per command (by name), and ``label`` (the action label's name, or None).
    """
    import numpy as np
    import pandas as pd

    info = dataset.info
    labels = dataset.action_labels
    frames = []
    for ep in dataset.episodes():
        n = len(ep["timestamps"])
        cols = {
            "episode_index": np.full(n, ep["index"], dtype=np.int64),
            "frame_index": np.arange(n, dtype=np.int64),
            "timestamp": ep["timestamps"],
        }
        for j, name in enumerate(info["state_names"]):
            cols[name] = ep["states"][:, j]
        for j, name in enumerate(info["command_names"]):
            cols[name] = ep["commands"][:, j]
        cols["label"] = [labels[i] if i >= 0 else None for i in ep["labels"]]
        frames.append(pd.DataFrame(cols))
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True)
