"""The text binarization methods by name: a module of names only, so that the command line can list
them without importing scipy (:mod:`cbm.fitting.text.binarize` does the work)."""

#: ``ica`` (the default): the candidates of ``ica-thesis`` and plain thresholds of seven colour
#: channels, the one the picker trained on real photos expects best (:mod:`cbm.fitting.text.picker`);
#: ``ica-thesis``: FastICA components (thesis Algorithm 2) and the classifier trained on generated
#: words (:mod:`cbm.fitting.text.binarize`); ``bss``: that pipeline on second-order SVD separation
#: (the thesis's alternative, :func:`cbm.fitting.text.ica.svd_bss`); then the baselines
METHODS = ("ica", "ica-thesis", "bss", "otsu", "niblack", "sauvola", "kittler")
BASELINES = METHODS[3:]
#: the methods that separate independent components (``--components`` writes them)
SEPARATING = METHODS[:3]
