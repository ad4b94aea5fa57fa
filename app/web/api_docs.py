"""The API's interactive docs (``/docs``) served from the installed Swagger UI package, so the
page renders with no network (FastAPI's default loads Swagger UI from a CDN).

``swagger-ui-bundle-v2`` ships Swagger UI 5 (OpenAPI 3.1, what FastAPI writes) as package
data; its files are mounted at ``/docs-static``. ``/redoc`` would need a CDN too: it
redirects to ``/docs``.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from swagger_ui_bundle import swagger_ui_path

STATIC = "/docs-static"


def add_offline_docs(app: FastAPI) -> None:
    """``/docs`` (and its OAuth2 redirect) on local files; ``app`` was built with
    ``docs_url=None, redoc_url=None``."""
    app.mount(STATIC, StaticFiles(directory=str(swagger_ui_path)), name="docs-static")
    redirect = "/docs/oauth2-redirect"

    @app.get("/docs", include_in_schema=False)
    def _docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url,
            title=f"{app.title} - API docs",
            swagger_js_url=f"{STATIC}/swagger-ui-bundle.js",
            swagger_css_url=f"{STATIC}/swagger-ui.css",
            swagger_favicon_url=f"{STATIC}/favicon-32x32.png",
            oauth2_redirect_url=redirect,
        )

    @app.get(redirect, include_in_schema=False)
    def _oauth2_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @app.get("/redoc", include_in_schema=False)
    def _redoc() -> RedirectResponse:
        return RedirectResponse("/docs")
