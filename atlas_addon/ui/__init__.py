"""N-panel: View3D › Sidebar › ATLAS; File › Import / Export entries."""

from .menus import MENUS
from .panels import PANEL_CLASSES

__all__ = ["MENUS", "PANEL_CLASSES"]
