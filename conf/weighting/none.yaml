defaults:
  - weighting_schema

name: none
