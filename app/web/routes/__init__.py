"""The API, one ``APIRouter`` per feature, in the order ``create_app`` includes them (the
order of ``/docs``)."""
