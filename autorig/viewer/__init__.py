"""``autorig view``: a browser viewer for a rigged output folder (three.js, vendored).

:mod:`autorig.viewer.server` serves the folder and the page on 127.0.0.1;
``static/`` holds the page (``index.html``, ``viewer.js``); ``vendor/three/`` the three.js
modules it imports, unmodified (MIT; version, licence and file list in its README.md, LICENSE, VERSION).
"""
