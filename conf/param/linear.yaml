defaults:
  - param_schema

name: linear
