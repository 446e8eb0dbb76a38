"""The lab: parameters, run records and the loop behind one facade, :class:`LabService`.

Private modules: ``params`` (the parameter store), ``recorder`` (run records),
``supervisor`` (the loop process and the lifecycle lock), ``state`` (the typed state model).
"""

from server.lab.core import LabService, PatchResult, Scope
from server.lab.state import LabState

__all__ = ["LabService", "LabState", "PatchResult", "Scope"]
