"""Live loop: streaming frames through the chip and the ROI pipeline, with recording."""
