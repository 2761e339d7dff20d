defaults:
  - loss_schema

name: l1
