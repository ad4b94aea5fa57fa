"""The web server's process: the FastAPI app (one router per feature), its request and answer
models, the offline API docs and the proxy to the 3D view."""
