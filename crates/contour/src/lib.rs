//! Stage 3: masks become fitted conductor centrelines (grouped polynomial fits, Z-score rejection, 200 resampled points)
