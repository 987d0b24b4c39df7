"""Routes of the live page: the page itself, the event stream, and stored history for replay.

``GET /`` serves a self-contained page (no CDN, no external script): the plotting library it
uses, uPlot (MIT, shipped in ``static/uplot/`` with its licence), is written into it here.
``GET /events`` is a server-sent event stream of every crane's state, ``rate`` times a
second. ``GET /history`` returns a crane's stored samples and verdicts between two times, for
replay (``station=`` picks another station of a fleet database). ``GET /fleet`` is every
station's cranes with their latest stored verdicts (``/fleet.json`` the same as JSON).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from importlib import resources

from aiohttp import web

from cranesense.store.database import SQLiteStore
from cranesense.stream.sockets import dumps

PAGE = "index.html"
FLEET_PAGE = "fleet.html"
UPLOT_JS = "uplot/uPlot.iife.min.js"
UPLOT_CSS = "uplot/uPlot.min.css"
_CSS_MARK = "<!-- uPlot: css -->"
_JS_MARK = "<!-- uPlot: js -->"


def page() -> bytes:
    """The live page with uPlot's script and style written in at their marks.

    One file, so that the token check, which lets only ``/`` through without a token, serves
    all the page needs before the operator has given one.
    """
    static = resources.files("cranesense.web.static")
    html = static.joinpath(PAGE).read_text("utf-8")
    css = static.joinpath(UPLOT_CSS).read_text("utf-8")
    js = static.joinpath(UPLOT_JS).read_text("utf-8")
    if "</script" in js.lower() or "</style" in css.lower():
        raise RuntimeError("uPlot's files would end the page's <script> or <style> early")
    for mark in (_CSS_MARK, _JS_MARK):
        if html.count(mark) != 1:
            raise RuntimeError(f"{PAGE} must hold the mark {mark!r} once")
    html = html.replace(_CSS_MARK, f"<style>{css}</style>")
    html = html.replace(_JS_MARK, f"<script>{js}</script>")
    return html.encode("utf-8")


def mount(
    app: web.Application,
    snapshot: Callable[[], dict],
    store: SQLiteStore | None = None,
    rate: float = 10.0,
    refresh: Callable[[], Awaitable[None]] | None = None,
) -> None:
    """Add ``/``, ``/events`` and ``/history`` to an aiohttp application.

    ``refresh``, if given, is awaited before a view's first frame: a worker pool gathers its
    workers' cards only while someone looks, and a new view must not open on old ones.
    """
    page_bytes = page()
    fleet_page = resources.files("cranesense.web.static").joinpath(FLEET_PAGE).read_bytes()
    # a fleet database holds many stations: replay this station's unless asked for another
    own_station = getattr(store, "station", None) if getattr(store, "fleet_wide", False) else None
    closing = asyncio.Event()

    async def on_shutdown(app: web.Application) -> None:
        closing.set()  # end the event streams so the server can stop at once

    async def index(request: web.Request) -> web.Response:
        return web.Response(body=page_bytes, content_type="text/html", charset="utf-8")

    async def events(request: web.Request) -> web.StreamResponse:
        response = web.StreamResponse(
            headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache"}
        )
        await response.prepare(request)
        try:
            if refresh is not None:
                await refresh()
            while not closing.is_set():
                data = dumps(snapshot())
                await response.write(f"data: {data}\n\n".encode())
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(closing.wait(), 1.0 / rate)
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        return response

    async def history(request: web.Request) -> web.Response:
        if store is None:
            raise web.HTTPNotFound(text="no store")
        try:
            crane = int(request.query["crane"])
            start = float(request.query.get("from", "-inf"))
            end = float(request.query.get("to", "inf"))
        except (KeyError, ValueError):
            raise web.HTTPBadRequest(text="give crane=<id>, from=<unix s>, to=<unix s>") from None
        station = request.query.get("station", own_station)
        samples = await asyncio.to_thread(store.samples, crane, start, end, station)
        verdicts = await asyncio.to_thread(store.verdicts, crane, start - 1.0, end + 1.0, station)
        body = dumps({"crane": crane, "samples": samples, "verdicts": verdicts})
        return web.Response(text=body, content_type="application/json")

    async def fleet(request: web.Request) -> web.Response:
        return web.Response(body=fleet_page, content_type="text/html", charset="utf-8")

    async def fleet_json(request: web.Request) -> web.Response:
        if store is None:
            raise web.HTTPNotFound(text="no store")
        cranes = await asyncio.to_thread(store.fleet)
        body = dumps({"cranes": cranes})
        return web.Response(text=body, content_type="application/json")

    app.on_shutdown.append(on_shutdown)
    app.router.add_get("/", index)
    app.router.add_get("/events", events)
    app.router.add_get("/history", history)
    app.router.add_get("/fleet", fleet)
    app.router.add_get("/fleet.json", fleet_json)
