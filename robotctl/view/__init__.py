"""``robotctl view``: a live view of a learning robot in the browser (the ``view`` extra).

The web server (:mod:`robotctl.view.server`, aiohttp) runs in its own process and talks to the
daemon (or ``robotctl sim --view``) only through the control socket; the page
(``static/index.html``, ``view.js``, ``view.css``: no build step, no external assets) polls it.
Nothing in the controller imports this package.
"""
