"""The one place the package starts a Meshcat server.

The HTML replays (``replay.html``) are recorded through Meshcat, which
always runs a small web server. :func:`StartMeshcat` binds it to the
loopback interface only, and says where it listens only when the user
asked to watch (``--meshcat`` on the command line): a replay-only server is
an implementation detail, not something to announce.
"""

import logging

_log = logging.getLogger(__name__)


def StartMeshcat(*, live: bool = False, host: str = "localhost"):
    """A ``pydrake.geometry.Meshcat`` on ``host``. With ``live``, its URL is
    logged at WARNING level (shown by default) so the user can open it;
    otherwise Drake's own "listening" notice is held back."""
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    params.host = host
    drake_logger = logging.getLogger("drake")
    level = drake_logger.level
    drake_logger.setLevel(max(level, logging.WARNING))
    try:
        meshcat = Meshcat(params)
    finally:
        drake_logger.setLevel(level)
    if live:
        _log.info("Meshcat: open %s to watch", meshcat.web_url())
    return meshcat
