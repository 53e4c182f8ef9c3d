# The layering rule (check_layers.cmake): no lower layer includes a server/ header or links a
# server/ library; in general each of algorithms < protocol < drivers < simulators < server
# uses only itself and the layers below. Checked on every source file and on the link graph
# of every library, which is recorded here at configure time (after all layers are defined).
set(sta_layers algorithms protocol drivers simulators server)

function(sta_targets_under dir out)
  get_property(ts DIRECTORY ${dir} PROPERTY BUILDSYSTEM_TARGETS)
  get_property(subs DIRECTORY ${dir} PROPERTY SUBDIRECTORIES)
  foreach(s ${subs})
    sta_targets_under(${s} more)
    list(APPEND ts ${more})
  endforeach()
  set(${out} ${ts} PARENT_SCOPE)
endfunction()

# The layer of a target: the first folder of its source directory ("" outside the layers).
function(sta_layer_of target out)
  get_target_property(dir ${target} SOURCE_DIR)
  file(RELATIVE_PATH rel ${CMAKE_SOURCE_DIR} ${dir})
  string(REGEX MATCH "^[^/]+" top "${rel}")
  if(top IN_LIST sta_layers)
    set(${out} ${top} PARENT_SCOPE)
  else()
    set(${out} "" PARENT_SCOPE)
  endif()
endfunction()

set(links "")
foreach(layer ${sta_layers})
  sta_targets_under(${CMAKE_SOURCE_DIR}/${layer} targets)
  foreach(t ${targets})
    get_target_property(type ${t} TYPE)
    set(deps "")
    if(NOT type STREQUAL "INTERFACE_LIBRARY")
      get_target_property(d ${t} LINK_LIBRARIES)
      if(d)
        list(APPEND deps ${d})
      endif()
    endif()
    get_target_property(d ${t} INTERFACE_LINK_LIBRARIES)
    if(d)
      list(APPEND deps ${d})
    endif()
    foreach(dep ${deps})
      string(REGEX REPLACE "^\\$<LINK_ONLY:(.*)>$" "\\1" dep "${dep}")
      if(TARGET ${dep})
        get_target_property(imported ${dep} IMPORTED)
        if(NOT imported)
          sta_layer_of(${dep} dep_layer)
          if(dep_layer)
            list(APPEND links "${t}|${layer}|${dep}|${dep_layer}")
          endif()
        endif()
      endif()
    endforeach()
  endforeach()
endforeach()
list(REMOVE_DUPLICATES links)
list(JOIN links "\n" links_text)
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/links.txt "${links_text}\n")

add_test(NAME LayeringCheck.NoLayerUsesALayerAboveIt
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DLINKS_FILE=${CMAKE_CURRENT_BINARY_DIR}/links.txt
          -P ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.cmake)
# The check can fail: on a tree whose driver includes a server header it must name the file.
add_test(NAME LayeringCheck.DetectsALowerLayerIncludingTheServer
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/violation -P ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.cmake)
set_tests_properties(LayeringCheck.DetectsALowerLayerIncludingTheServer PROPERTIES
  PASS_REGULAR_EXPRESSION "drivers/camera/uses_server.hpp includes server/tools.hpp: drivers/ may include only algorithms/, protocol/, drivers/")
# And on a link graph where a driver library links a server library.
add_test(NAME LayeringCheck.DetectsALowerLibraryLinkingTheServer
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/violation/no_sources
          -DLINKS_FILE=${CMAKE_CURRENT_SOURCE_DIR}/violation/links.txt -P ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.cmake)
set_tests_properties(LayeringCheck.DetectsALowerLibraryLinkingTheServer PROPERTIES
  PASS_REGULAR_EXPRESSION "library sta_camera \\(drivers/\\) links sta_tools \\(server/\\): drivers/ may use only algorithms/, protocol/, drivers/")
