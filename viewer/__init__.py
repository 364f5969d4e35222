"""The GPU side (``cbm.viewer``): the one render core, its GL plumbing, the headless renderer and
the interactive glfw + imgui viewer."""
