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

if __name__ == "__main__":
    from meshcat.servers.zmqserver import main

    main()
