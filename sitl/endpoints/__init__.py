"""The SITL as a networked vehicle: the PX4-like MAVLink vehicle (``mavlink_vehicle`` with
``px4_emulation``, ``px4_inputs``, ``px4_telemetry``), the ROSflight board
(``rosflight_vehicle``), the pad camera component beside PX4 SIH (``sih_camera`` with
``sih_truth``, its truth channel ``sih_channel``, and ``truth_port``: an SIH-like truth
stream from the emulation) and the ``aerolearn sitl`` command line (``cli``)."""
