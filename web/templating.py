"""The pages' templates: one Jinja2 environment (autoescaped, the presenters' filters) and
`render`, which every HTML route uses (`web.routes.pages`, `web.routes.ladder`)."""

from __future__ import annotations

import functools
from typing import Any

from fastapi import Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates
from jinja2 import Environment, PackageLoader, select_autoescape

from web.presenters import duration, format_details, num, pct, when


@functools.cache
def templates() -> Jinja2Templates:
    """The templates of `web/templates`, built once per process."""
    env = Environment(
        loader=PackageLoader("web", "templates"),
        autoescape=select_autoescape(),
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters.update(num=num, pct=pct, when=when, duration=duration, details=format_details)
    return Jinja2Templates(env=env, context_processors=[_common])


def _common(request: Request) -> dict[str, Any]:
    try:
        static = request.url_for("static", path="style.css").path
    except Exception:  # an error page outside the router: fall back to the mount point
        static = "/static/style.css"
    return {"stylesheet": static, "current_path": request.url.path}


def render(request: Request, name: str, *, status: int = 200, **context: Any) -> HTMLResponse:
    """The template `name` rendered with `context` (and the stylesheet's path and the
    request's path, which every page uses)."""
    return templates().TemplateResponse(request, name, context, status_code=status)
