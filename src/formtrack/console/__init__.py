"""The operator console: a web page served by formtrack from which a person drives the leader
online and watches every run live (``formtrack console``).

- :mod:`formtrack.console.session`: the small thread-safe API of the run behind the page
  (:class:`Session`) and the :class:`Frame` it publishes; :mod:`~formtrack.console.base` what
  every run shares; :mod:`~formtrack.console.simulated` simulated robots in real time,
  :mod:`~formtrack.console.live` emulated or real robots; :mod:`~formtrack.console.run` the
  command as a function;
- :mod:`formtrack.console.protocol`: the WebSocket protocol, every client message validated;
- :mod:`formtrack.console.hub`: the WebSocket clients (one controls, the others watch), their
  commands, the state and event streams, the end of the run;
- :mod:`formtrack.console.server`: the Starlette application served by uvicorn (token,
  ``Origin`` check, security headers), :func:`~formtrack.console.server.serve`;
- ``static/``: the page (plain files, no build step, nothing loaded from elsewhere).

The protocol and the security model are documented in ``docs/console.md``.
"""

#: Where ``formtrack console`` listens unless told otherwise (loopback: this machine only).
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
