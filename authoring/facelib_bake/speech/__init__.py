"""Speech: phonemes from espeak-ng, visemes, coarticulation, and the rest of a talking
face (ambient expression, brows, blinks, head motion)."""
