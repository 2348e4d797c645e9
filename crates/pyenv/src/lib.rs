//! Python bindings of `uav-env` (filled by the Python-package issue).
