# Not implemented yet: runs with this backbone fail with "not implemented" (recorded like any failure).
defaults:
  - placeholder_schema

name: splatam
