"""Front end, per frame: mask filtering, 3D lifting (Eq. 3), BOX_PCA, motion (Eq. 1-2), appearance."""
