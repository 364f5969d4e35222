"""The interactive viewer's user interface: state (no GL, glfw or imgui), input handling, panels.

``state`` and ``input`` are plain Python over :class:`~cbm.viewer.ui.state.ViewerState`, so tests drive
them without a window; ``panels`` is the only module here that calls imgui.
"""
