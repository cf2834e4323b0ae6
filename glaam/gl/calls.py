"""The GL calls of one sampling, as a compiled caller makes them: entry points and handles.

The compiled search (:mod:`glaam.tracking.kernel`) runs its whole loop in one
numba call and samples through ``sample.comp`` from inside it: per evaluation
it writes the positions into the kernel's uniform block, dispatches, and
reads the samples and their validity back, by calling the GL entry points
directly (moderngl's wrappers would need Python between the calls).  Before
the loop it binds what the dispatch reads, so whatever moderngl bound since
does not matter.  :func:`sampling_handles` gathers the entry points and
object names in an ``int64`` array indexed by the constants below (the
entry points from :func:`glaam.gl.context.proc_address`).

Non-DSA calls only (``glBindBuffer`` and ``glBufferSubData`` on the copy
targets), so any GL with compute shaders (4.3) serves.
"""

from __future__ import annotations

import numpy as np

# GL enums (GL/glcorearb.h)
GL_TEXTURE_2D = 0x0DE1
GL_TEXTURE0 = 0x84C0
GL_UNIFORM_BUFFER = 0x8A11
GL_SHADER_STORAGE_BUFFER = 0x90D2
GL_COPY_READ_BUFFER = 0x8F36
GL_COPY_WRITE_BUFFER = 0x8F37
GL_BUFFER_UPDATE_BARRIER_BIT = 0x00000200

#: the entry points, in the order of the handles' first slots
FUNCTIONS = ("glUseProgram", "glBindBufferBase", "glActiveTexture", "glBindTexture", "glBindBuffer",
             "glBufferSubData", "glGetBufferSubData", "glDispatchCompute", "glMemoryBarrier")
(USE_PROGRAM, BIND_BUFFER_BASE, ACTIVE_TEXTURE, BIND_TEXTURE, BIND_BUFFER, BUFFER_SUB_DATA,
 GET_BUFFER_SUB_DATA, DISPATCH_COMPUTE, MEMORY_BARRIER) = range(len(FUNCTIONS))
#: then the objects and numbers of one sampling: the program, the positions' uniform buffer and its
#: binding, the samples' storage buffer and its binding, the frame texture and its unit, the work
#: groups, the byte offset of the validity in the samples' buffer
(PROGRAM, POSITIONS, POSITIONS_BINDING, SAMPLES, SAMPLES_BINDING, FRAME, FRAME_UNIT, GROUPS,
 VALID_OFFSET) = range(len(FUNCTIONS), len(FUNCTIONS) + 9)
N_HANDLES = VALID_OFFSET + 1


def sampling_handles(entry_points, program: int, positions: int, positions_binding: int, samples: int,
                     samples_binding: int, frame_unit: int, groups: int, valid_offset: int) -> np.ndarray:
    """``(N_HANDLES,)`` int64: ``entry_points`` (addresses in :data:`FUNCTIONS`' order), then one
    sampling's objects; the frame texture's slot (:data:`FRAME`) is 0 until a frame is set."""
    handles = np.zeros(N_HANDLES, np.int64)
    handles[: len(FUNCTIONS)] = entry_points
    handles[PROGRAM:] = (program, positions, positions_binding, samples, samples_binding, 0, frame_unit, groups,
                         valid_offset)
    return handles
