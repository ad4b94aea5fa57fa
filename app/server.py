"""The playground's public entry points (``from app.server import Playground, ServeCfg``, as the
tools and docs use them); they live in :mod:`app.web.server`."""

from app.web.server import Playground, ServeCfg, serve

__all__ = ["Playground", "ServeCfg", "serve"]
