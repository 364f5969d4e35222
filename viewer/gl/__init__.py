"""OpenGL plumbing: headless contexts, shader loading and programs (moderngl)."""
