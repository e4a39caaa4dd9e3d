"""The dashboard's model: per-client session state, the scenario catalog and index, the words
every number is said in, and the background Table 1. No viser here (``tests/test_app_house.py``
checks): what is in ``model`` runs, and is tested, without a browser or a server. See
``app/README.md`` for the layers and the one direction of imports."""
