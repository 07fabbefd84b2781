"""Flight data: the in-memory replay buffer (``buffer``), its crash-safe journal
(``journal``, ``journal_format``, ``diskio``), the Parquet dataset (``dataset``,
``dataset_info``) and the recorder that ties them to episodes (``recorder``)."""
