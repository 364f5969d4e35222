"""Component-based text segmentation (thesis chapter 4): ICA of colour channels or multi-light
photos, global and local thresholds, the connected-component text classifier, and a generated
benchmark for Table 4.1.

Nothing here imports GL; everything is numpy/scipy.
"""
