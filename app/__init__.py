"""The shell around drrl_core, in two processes: the web server (``app.web``: the FastAPI app,
its routes and the proxy to the 3D view) and the simulation process (``app.sim``: the runner,
its recorder and readouts; ``app.view``: the viser view drawn beside it). ``app.devtools``
holds the ``drrl`` command line and the tools that drive the playground from outside."""
