defaults:
  - weighting_schema

name: scharr
