"""The applications built on the library: the thesis depth-camera study (:mod:`.thesis`), the Pepper whiteboard
study (:mod:`.pepper`) and the comparison of two finished studies (:mod:`.compare`). Shared machinery is in
:mod:`.common`. Nothing here is imported by the library packages (scene, render, sensors, dataset, metrology,
fusion)."""
