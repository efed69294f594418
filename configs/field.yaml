# Field preset: sensor-pod scans of sorghum in the field. Every key is optional; a missing key
# keeps its built-in default, and `<tool> --help` lists all keys with their defaults.
reconstruct:
  colmap:
    binary: colmap
segment:
  features:
    k_normals: 15
phenotype:
  nodes:
    radius_expansion: 0.25
