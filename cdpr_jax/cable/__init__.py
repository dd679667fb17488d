"""Cable models: tension laws, material identification, catenaries."""
