"""ROSflight firmware dialect (``rosflight.xml``) and its generated Python module."""
