//! SAM2 video segmentation on candle: Hiera trunk, FPN neck, prompt encoder, mask decoder, memory encoder and attention, streaming predictor
