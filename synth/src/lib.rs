//! Software renderer writing BOP datasets with colour-code ground truth for sccn training.
