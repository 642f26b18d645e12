"""Files in and out: TOML configuration (:mod:`~bbtool.files.config`), staged all-or-nothing
outputs and CSV/JSON writers (:mod:`~bbtool.files.io`), and the C99 export of a sampled-data
controller for a rig's firmware (:mod:`~bbtool.files.export`)."""
