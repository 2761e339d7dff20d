defaults:
  - param_schema

name: log
