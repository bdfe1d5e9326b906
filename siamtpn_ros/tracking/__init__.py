"""tracker_node and what it needs: parameters, frame admission, image conversion."""
