"""The real-time service on the companion computer: settings (``settings``), the
composition root (``app``), the asyncio service (``service``), per-episode bookkeeping
(``episode``), telemetry intake and the altitude filter (``telemetry``), the authority
arbiter (``arbiter``), the safety envelope (``envelope``) and the status line (``status``)."""
