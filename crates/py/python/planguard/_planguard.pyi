"""Type stubs of the Rust extension (crates/py/src)."""

from os import PathLike
from typing import Any, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_Array = npt.ArrayLike

__version__: str

class PlanguardError(Exception):
    """An error from planguard; the message says what is wrong and where."""

class FailureAwarePlan:
    """A failure-aware plan bundle written by ``planguard learn``."""

    @staticmethod
    def load(path: _Path) -> "FailureAwarePlan": ...
    @property
    def actions(self) -> list[str]: ...
    @property
    def features(self) -> list[str]: ...
    @property
    def window_len(self) -> int: ...
    @property
    def thresholds(self) -> dict[str, float]: ...
    @property
    def manifest(self) -> dict[str, Any]: ...
    def detector(self, action: str) -> "Detector": ...
    def monitor(
        self,
        online: bool = False,
        period_s: float = 0.1,
        window_s: Optional[float] = None,
        rate_hz: float = 50.0,
        confirm: int = 3,
        online_kinds: Optional[Sequence[str]] = None,
    ) -> "Monitor": ...
    def describe(self) -> str: ...

class Detector:
    """One action kind's Detector in a plan."""

    def check(self, states: _Array) -> tuple[bool, float]: ...
    @property
    def kind(self) -> str: ...
    @property
    def threshold(self) -> float: ...

class Monitor:
    """A streaming check: ``start(action)``, ``push(row)`` per step, ``end()``."""

    def start(self, action: str) -> None: ...
    def push(self, row: _Array) -> Optional[dict[str, Any]]: ...
    def end(self) -> dict[str, Any]: ...
    @property
    def running(self) -> Optional[str]: ...

class ActionModel:
    """A trained Action Model (BiLSTM over sliding windows, per-step vote)."""

    @staticmethod
    def load(path: _Path) -> "ActionModel": ...
    @property
    def input_dim(self) -> int: ...
    @property
    def num_classes(self) -> int: ...
    def label_steps(
        self, sequence: _Array, decode: str = "vote", switch_penalty: float = 0.0, min_segment: int = 0
    ) -> npt.NDArray[np.int64]: ...
    def segment(
        self, sequence: _Array, decode: str = "vote", switch_penalty: float = 0.0, min_segment: int = 0
    ) -> list[tuple[int, int, int]]: ...

class Dmp:
    """A Dynamic Movement Primitive over named degrees of freedom."""

    @staticmethod
    def fit(
        t: _Array,
        y: _Array,
        names: Optional[Sequence[str]] = None,
        n_basis: int = 30,
        angular: Optional[Sequence[str]] = None,
        formulation: str = "park2008",
        regression: str = "least_squares",
    ) -> "Dmp": ...
    @staticmethod
    def load(path: _Path) -> "Dmp": ...
    def save(self, path: _Path) -> None: ...
    def rollout(
        self,
        start: Optional[_Array] = None,
        goal: Optional[_Array] = None,
        duration: Optional[float] = None,
        dt: float = 0.01,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    @property
    def names(self) -> list[str]: ...
    @property
    def duration(self) -> float: ...

class Dataset:
    """A planguard dataset folder (docs/dataset.md)."""

    @staticmethod
    def open(path: _Path) -> "Dataset": ...
    @property
    def info(self) -> dict[str, Any]: ...
    @property
    def state_names(self) -> list[str]: ...
    @property
    def action_labels(self) -> list[str]: ...
    def __len__(self) -> int: ...
    def indices(self) -> list[int]: ...
    def episode(self, index: int) -> dict[str, Any]: ...
    def episodes(self) -> list[dict[str, Any]]: ...
