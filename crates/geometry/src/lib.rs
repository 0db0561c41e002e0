//! Stage 4a: pixels become metres (pixel scale, vanishing-point IPM + ELT, span-plane back-projection)
