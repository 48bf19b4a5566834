"""N-panel: View3D › Sidebar › ATLAS."""

from .panels import PANEL_CLASSES

__all__ = ["PANEL_CLASSES"]
