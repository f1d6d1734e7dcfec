"""The z loop: controller, sample-synchronous closed loop on the bench, design from the
measurement, closed-loop measurement and raster imaging."""
