"""The component-based model (thesis chapter 3): the fit (:mod:`.fit`), its shadow classifier
(:mod:`.shadows`), its direct, specular and global terms (:mod:`.terms`) and compiled kernels
(:mod:`.kernels`)."""
