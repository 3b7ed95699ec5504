"""imulog.recorder.offline: what turns files into session files, without a port.

- :mod:`.csv_import`: CSV logs and a TOML mapping -> a session (``imulog import csv``);
- :mod:`.reparse`: a session's recorded raw bytes read again with a parser (``imulog reparse``);
- :mod:`.recovery`: a complete, indexed copy of a session file cut short (``imulog recover``).
"""
