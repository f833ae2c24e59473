"""The on-board daemon (``robotctl run``): resume and reconnection (``service``), the live run
behind the control socket (``live``, ``control``), systemd's sd_notify (``sdnotify``) and the
feed ``robotctl view`` reads (``view_feed``)."""
