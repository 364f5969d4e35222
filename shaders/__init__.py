"""The GLSL sources of the render core, shipped as package data; ``include/`` holds the shared
parts (lights, colour, models), loaded by :class:`cbm.viewer.gl.shaders.ShaderLoader`."""
