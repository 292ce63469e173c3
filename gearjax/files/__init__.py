"""What gearjax reads: gearbox files (`gearbox_file`), measured recordings (`recording`)
and calibration targets (`targets`)."""
