"""Team plans as routes and sorties, decoded in continuous time (see `planner.sorties.decoder`)."""

from planner.sorties.decoder import Decoder
from planner.sorties.model import BREAK, Decoded, Routes

__all__ = ["BREAK", "Decoded", "Decoder", "Routes"]
