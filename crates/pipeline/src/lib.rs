//! The streaming core: frame source -> segmenter -> contours -> geometry -> signal -> sink
