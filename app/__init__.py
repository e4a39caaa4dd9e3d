"""The cobev dashboard (``cobev serve``, ``python -m cobev_app``), installed from ``app/``: its
layers and components are in ``app/README.md``."""
