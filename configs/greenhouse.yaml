# Greenhouse preset: turntable RGB-D scans of potted sorghum. Keys as in field.yaml.
reconstruct:
  colmap:
    binary: colmap
segment:
  features:
    k_normals: 15
phenotype:
  nodes:
    radius_expansion: 0.25
