from typing import Any

from ._planguard import (
    ActionModel as ActionModel,
    Dataset as Dataset,
    Detector as Detector,
    Dmp as Dmp,
    FailureAwarePlan as FailureAwarePlan,
    Monitor as Monitor,
    PlanguardError as PlanguardError,
    __version__ as __version__,
)

def episodes_frame(dataset: Dataset) -> Any: ...
