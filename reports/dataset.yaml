# Supplementary Table "Overview of our RawSLAM dataset" (tab:dataset), measured from scene folders under
# --data-root (frames, resolution, duration, GT path length, dynamic range of the hdr/ stream).
title: Overview of the RawSLAM dataset
paper_label: tab:dataset
layout: dataset
scenes: [bottles, boxes, cabin, candles, christmas, coffee, coat_rack, kitchen, nerdy_robot, small_city]
published: published/dataset.csv
