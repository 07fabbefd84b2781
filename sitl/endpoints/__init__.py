"""The SITL as a networked vehicle: the PX4-like MAVLink vehicle (``mavlink_vehicle`` with
``px4_emulation``, ``px4_inputs``, ``px4_telemetry``), the ROSflight board
(``rosflight_vehicle``) and the ``aerolearn sitl`` command line (``cli``)."""
