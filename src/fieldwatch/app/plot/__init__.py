"""Pictures of a solved run: uncertainty maps, a sampled field, an animation, diagnostics.

One module per idea, the public names re-exported here:

- :mod:`.run`: :class:`Run` (a solved scenario: its path and ``Σ(t)`` between
  samples), :func:`load_run`, :func:`check_times`, :func:`field_times`;
- :mod:`.maps`: :func:`plot_uncertainty`, :func:`plot_uncertainty_panels`, the
  paper's Figs 2–4, the pointwise uncertainty ``w_M C(q) Σ(t) C(q)ᵀ`` over the
  domain with the trajectory up to ``t`` (black line), the robot (yellow circle)
  and the basis centres (crosses);
- :mod:`.field`: :func:`plot_field`, the paper's Fig. 1, one sampled realisation
  ``φ(q, t) = C(q) x(t)``;
- :mod:`.animation`: :func:`animate`, robot and uncertainty map over the
  horizon, GIF (Pillow) or MP4 (ffmpeg);
- :mod:`.diagnostics`: :func:`plot_diagnostics` and its parts: ``tr(MΣ(t))``,
  ``‖u(t)‖``, the Hamiltonian (8), the costates, and the costs of the solver's
  candidates, with a detail window when the robot goes round many times
  (:func:`detail_window`);
- :mod:`.simulation`: the Monte Carlo's and the estimator's pictures
  (:func:`plot_error`, :func:`plot_fields`, :func:`plot_estimate`);
- :mod:`.files`: :func:`write_figures`, the figure files of a run directory;
- :mod:`.drawing`: what the maps share (colour scales, contours, markers,
  panel grids); not re-exported.

Figures are ``matplotlib.figure.Figure`` objects made without pyplot, so no
GUI backend is involved and nothing is ever shown. Each function takes an
optional ``ax`` (or ``fig``) to draw into and returns what it drew.
"""

from ..runs import Run as Run
from ..runs import check_times as check_times
from ..runs import field_times as field_times
from ..runs import load_run as load_run
from .animation import MAX_FRAMES as MAX_FRAMES
from .animation import animate as animate
from .diagnostics import candidate_costs as candidate_costs
from .diagnostics import detail_window as detail_window
from .diagnostics import motion_period as motion_period
from .diagnostics import plot_candidates as plot_candidates
from .diagnostics import plot_costates as plot_costates
from .diagnostics import plot_diagnostics as plot_diagnostics
from .diagnostics import plot_hamiltonian as plot_hamiltonian
from .diagnostics import plot_speed as plot_speed
from .diagnostics import plot_trace as plot_trace
from .field import plot_field as plot_field
from .field import sample_field as sample_field
from .files import FIGURE_FILES as FIGURE_FILES
from .files import WHAT_CHOICES as WHAT_CHOICES
from .files import write_figures as write_figures
from .maps import MapArtists as MapArtists
from .maps import plot_uncertainty as plot_uncertainty
from .maps import plot_uncertainty_panels as plot_uncertainty_panels
from .maps import uncertainty as uncertainty
from .maps import uncertainty_label as uncertainty_label
from .simulation import plot_error as plot_error
from .simulation import plot_estimate as plot_estimate
from .simulation import plot_fields as plot_fields
