"""Files in and out: captures (capture.json, .lp), images, the OpenEXR model file, RTI .ptm files."""
