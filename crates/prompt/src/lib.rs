//! Stage 1: an operator's tap becomes a sub-pixel conductor prompt by line-centre adsorption
