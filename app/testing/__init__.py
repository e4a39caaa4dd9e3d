"""Test probes, not dashboard code: a websocket client that speaks the browser's messages and
the real-Chromium probe (``headless``), for the tests and ``benchmarks/``. Nothing in the
dashboard imports this package (``tests/test_app_house.py`` checks)."""
