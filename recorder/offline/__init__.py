"""imulog.recorder.offline: what turns files into session files, without a port.

- :mod:`.csv_session`: CSV logs and a TOML mapping -> a session (``imulog import csv``), from
  :mod:`.csv_mapping` (the mapping file, checked) and :mod:`.csv_reading` (a CSV file -> stamps
  and SI values);
- :mod:`.reparse`: a session's recorded raw bytes read again with a parser (``imulog reparse``);
- :mod:`.recovery`: a complete, indexed copy of a session file cut short (``imulog recover``).
"""
