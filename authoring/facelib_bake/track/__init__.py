"""Animation tracks (schemas/track.schema.json): the model, and importers of the formats
face-capture and lip-sync tools write (one file per format)."""
