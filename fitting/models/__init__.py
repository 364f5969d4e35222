"""The relighting models: their light bases, fits (PTM, CBM), settings, numpy reference renderer
(the shaders' twin), normals, and display-space PTMs for RTI files."""
