"""clfluid studio: in-betweens live in the browser (``clfluid studio SOURCE``).

:mod:`~clfluid.studio.session` is what is shown (no web server: usable from Python),
:mod:`~clfluid.studio.params` checks requests, :mod:`~clfluid.studio.app` is the web app
(Starlette), :mod:`~clfluid.studio.server` serves it (uvicorn), :mod:`~clfluid.studio.export`
saves a view as a run, ``static/`` holds the page. The web server is the optional extra
``clfluid[studio]``; nothing here is imported by the rest of clfluid.
"""
