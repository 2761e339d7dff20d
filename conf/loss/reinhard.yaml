defaults:
  - loss_schema

name: reinhard
