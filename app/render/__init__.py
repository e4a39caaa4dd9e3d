"""What turns the model into pixels: colours, GLB geometry, the scene layers, the drawing of a
frame and a result, the camera's fit, the legend, the Paper tab's figures and the playback
export. Imports ``model``, never ``gui`` or the server (``app/README.md``)."""
