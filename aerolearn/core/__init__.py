"""The shared vocabulary every layer may import: state and command types (``types``), config
checking (``config``), the exception hierarchy (``errors``), the clock (``clock``) and the
operating system's real-time settings (``realtime``). Nothing here imports the rest of
aerolearn or the SITL; this package (with two protocol modules of ``links``) is also the named
interface through which ``sitl`` uses aerolearn."""
