# The layering rule, checked on the sources and on the link graph (run by CTest, see
# CMakeLists.txt beside this file). Layers, lowest first:
#   algorithms < protocol < drivers < simulators < server
# A file or library of one layer may use only its own layer and those below it: no lower layer
# includes a server/ header or links a server/ library (the server knows the tools, not the
# other way round).
#   cmake -DSOURCE_DIR=<tree> [-DLINKS_FILE=<file>] -P check_layers.cmake
# LINKS_FILE lines are "target;layer;dependency;dependency layer" (written at configure time).
set(layers algorithms protocol drivers simulators server)

function(rank_of layer out)
  list(FIND layers "${layer}" r)
  set(${out} ${r} PARENT_SCOPE)
endfunction()

function(allowed_below rank out)
  set(names "")
  foreach(i RANGE ${rank})
    list(GET layers ${i} n)
    list(APPEND names "${n}/")
  endforeach()
  list(JOIN names ", " s)
  set(${out} "${s}" PARENT_SCOPE)
endfunction()

# Counts and names a use of layer `used` from layer `layer` that goes upwards.
set(violations 0)
function(check_use layer used what verb)
  rank_of(${layer} own)
  rank_of("${used}" r)
  if(r GREATER own)
    allowed_below(${own} ok)
    message("layering: ${what}: ${layer}/ may ${verb} only ${ok}")
    math(EXPR n "${violations} + 1")
    set(violations ${n} PARENT_SCOPE)
  endif()
endfunction()
foreach(layer ${layers})
  file(GLOB_RECURSE files RELATIVE ${SOURCE_DIR} ${SOURCE_DIR}/${layer}/*.cpp ${SOURCE_DIR}/${layer}/*.hpp
       ${SOURCE_DIR}/${layer}/*.h ${SOURCE_DIR}/${layer}/*.c)
  foreach(f ${files})
    file(STRINGS ${SOURCE_DIR}/${f} lines REGEX "^[ \t]*#[ \t]*include[ \t]*[<\"]([a-z_]+)/")
    foreach(line ${lines})
      string(REGEX MATCH "[<\"]([a-z_]+)/([^>\"]*)" m "${line}")
      check_use(${layer} ${CMAKE_MATCH_1} "${f} includes ${CMAKE_MATCH_1}/${CMAKE_MATCH_2}" "include")
    endforeach()
  endforeach()
endforeach()

if(LINKS_FILE)
  file(STRINGS ${LINKS_FILE} links)
  foreach(l ${links})
    string(REPLACE "|" ";" l "${l}")
    list(GET l 0 target)
    list(GET l 1 layer)
    list(GET l 2 dep)
    list(GET l 3 dep_layer)
    check_use(${layer} ${dep_layer} "library ${target} (${layer}/) links ${dep} (${dep_layer}/)" "use")
  endforeach()
endif()

if(violations GREATER 0)
  message(FATAL_ERROR "layering: ${violations} violation(s) of algorithms < protocol < drivers < simulators < server")
endif()
message(STATUS "layering: no file or library uses a layer above its own")
