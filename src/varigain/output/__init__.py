"""What runs leave behind: results folders, figures, pictures, the replay, HTML pages."""
