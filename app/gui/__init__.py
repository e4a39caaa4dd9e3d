"""The per-client GUI: the side panel's tabs, the story panel over the canvas, the served page's
script and stylesheet, and the results panel's background refresh. Widgets only call the
client's named callbacks (``cobev_app.controller.ClientApp.on_*``). Imports ``model`` and
``render``, never the server (``app/README.md``)."""
