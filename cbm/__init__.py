"""cbm: relightable textures from multi-light photographs.

The installed package holds, as subpackages, the folders of the repository: ``cbm.fitting`` (the
library: captures in, models out; no GL), ``cbm.viewer`` (the render core and the interactive
viewer), ``cbm.shaders`` and ``cbm.assets`` (package data), and ``cbm.cli`` (the ``cbm`` command
line, a front end above both).  docs/ARCHITECTURE.md maps them.
"""

__version__ = "0.1.0"
