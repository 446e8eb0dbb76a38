"""The lab: parameters, run records and the loop behind one facade, :class:`Lab`.

Private modules: ``params`` (the parameter store), ``recorder`` (run records),
``supervisor`` (the loop process and the lifecycle lock), ``state`` (the typed state model).
"""

from server.lab.core import Lab, PatchResult, Scope
from server.lab.state import LabState

__all__ = ["Lab", "LabState", "PatchResult", "Scope"]
