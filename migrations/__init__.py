"""Numbered SQL migrations (``NNN_name.sql``), applied in order by ``m2store`` on open and
recorded in the ``m2_migrations`` table.  Never edit an applied file: add a new one."""
