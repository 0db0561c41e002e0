//! The streaming core: a frame/sensor source -> a `Segmenter` per conductor -> contours ->
//! geometry -> signal -> sinks. `gallop measure`, `gallop demo`, `gallop eval` and the
//! benchmarks all run through it; there is no second pipeline.
