"""Speed: the speed switches of the conv stacks, process settings, and `alda bench`."""
