"""meshcat's server with its web server bound to 127.0.0.1 only.

meshcat 0.3.2 binds the ZMQ socket to 127.0.0.1 but calls ``Application.listen(port)`` without
an address, so its web server listens on every interface. This entry point runs meshcat's own
server with ``listen`` pinned to the loopback address.
"""

import tornado.web

_listen = tornado.web.Application.listen


def _listen_on_loopback(self, port, address=None, **kwargs):
    return _listen(self, port, address="127.0.0.1", **kwargs)


tornado.web.Application.listen = _listen_on_loopback



def _die_with_parent() -> None:
    """End this server when the process that started it ends, even by SIGKILL (no cleanup runs there).

    On Linux the kernel sends SIGTERM when the parent dies (``PR_SET_PDEATHSIG``); everywhere a
    thread also polls the parent's pid. The parent's pid comes in ``ISM_ROBOT_PARENT_PID``: if it
    is already gone (it died before this line), the server stops at once.
    """
    import os
    import signal
    import sys
    import threading
    import time

    parent = int(os.environ.get("ISM_ROBOT_PARENT_PID", "0") or 0)
    if not parent:
        return
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the polling thread below still does it
    if os.getppid() != parent:
        os._exit(0)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


if __name__ == "__main__":
    _die_with_parent()
    from meshcat.servers.zmqserver import main

    main()
