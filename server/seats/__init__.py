"""A class of sandbox seats beside the ordinary arm (``flexarm serve --seats N``).

Private modules: ``seat`` (one seat's lab, as the ordinary endpoints see it), ``classroom`` (the
class: hidden masses, secrets, the instructor's actions), ``archive`` (every seat's records in one zip).
"""

from server.seats.classroom import SEAT_MASS_RANGE_KG, Classroom, seat_masses
from server.seats.seat import SeatLab

__all__ = ["SEAT_MASS_RANGE_KG", "Classroom", "SeatLab", "seat_masses"]
