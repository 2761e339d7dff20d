# Zero motion: every estimated pose equals the first GT pose. The trivial reference row of every table.
defaults:
  - static_schema

name: static
