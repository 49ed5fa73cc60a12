# Every repository path that README.md, docs/*.md and the --help texts of qmigrate and qlab
# name must exist: a reader who follows one finds the file.
#   cmake -DSOURCE_DIR=<repo> [-DQMIGRATE=<binary>] [-DQLAB=<binary>] [-DWORK_DIR=<dir>]
#         -P paths_test.cmake
# A path is a word that starts with a top-level folder of the repository (lib/, docs/, ...) or
# names a top-level file; `*` globs must match something, `{a,b}` lists are expanded. Markdown
# links to local files are checked relative to the document.
cmake_minimum_required(VERSION 3.25)
if(NOT WORK_DIR)
  set(WORK_DIR "${CMAKE_CURRENT_BINARY_DIR}")
endif()

set(top_dirs "\\.ci|app|bench|cmake|docs|lib|migrations|schemas|scripts|tests")
set(top_files "README\\.md|CHANGELOG\\.md|CMakeLists\\.txt|\\.clang-format")
set(word_chars "A-Za-z0-9_./{},*@+-")
set(missing "")
set(checked 0)

# Expands one level of {a,b,c} in `path` into the list `out`.
function(expand_braces path out)
  if(path MATCHES "^([^{]*){([^}]*)}(.*)$")
    set(head "${CMAKE_MATCH_1}")
    set(tail "${CMAKE_MATCH_3}")
    string(REPLACE "," ";" alternatives "${CMAKE_MATCH_2}")
    set(result "")
    foreach(a IN LISTS alternatives)
      expand_braces("${head}${a}${tail}" more)
      list(APPEND result ${more})
    endforeach()
    set(${out} "${result}" PARENT_SCOPE)
  else()
    set(${out} "${path}" PARENT_SCOPE)
  endif()
endfunction()

# Checks `path` (relative to `base`), named in `where`; appends to `missing`.
macro(check_path base path where)
  expand_braces("${path}" expanded)
  foreach(p IN LISTS expanded)
    math(EXPR checked "${checked} + 1")
    if(p MATCHES "[*]")
      file(GLOB hits "${base}/${p}")
      if(NOT hits)
        list(APPEND missing "${where}: ${p} (matches nothing)")
      endif()
    elseif(NOT EXISTS "${base}/${p}")
      list(APPEND missing "${where}: ${p}")
    endif()
  endforeach()
endmacro()

# The repository paths in `text`, checked against SOURCE_DIR.
function(check_text text where)
  # A path starts at the beginning or after a character that cannot be part of it, so that
  # build/app/qlab is not read as app/qlab.
  string(REGEX MATCHALL "(^|[^${word_chars}])((${top_dirs})/[${word_chars}]*|(${top_files}))"
         words "${text}")
  foreach(w IN LISTS words)
    string(REGEX REPLACE "^[^${word_chars}]" "" w "${w}")
    string(REGEX REPLACE "[.,]+$" "" w "${w}")  # the end of a sentence
    string(REGEX REPLACE "/$" "" w "${w}")
    check_path("${SOURCE_DIR}" "${w}" "${where}")
  endforeach()
  set(missing "${missing}" PARENT_SCOPE)
  set(checked "${checked}" PARENT_SCOPE)
endfunction()

# CMake lists do not split inside [...], and ; separates them: neither may reach a list.
function(read_clean file out)
  file(READ "${file}" text)
  string(REPLACE ";" " " text "${text}")
  string(REPLACE "\\" " " text "${text}")
  string(REPLACE "](" " LINK:" text "${text}")
  string(REPLACE "[" " " text "${text}")
  string(REPLACE "]" " " text "${text}")
  set(${out} "${text}" PARENT_SCOPE)
endfunction()

file(GLOB documents "${SOURCE_DIR}/README.md" "${SOURCE_DIR}/docs/*.md")
foreach(doc IN LISTS documents)
  read_clean("${doc}" text)
  file(RELATIVE_PATH name "${SOURCE_DIR}" "${doc}")
  check_text("${text}" "${name}")
  # Markdown links to local files, relative to the document.
  get_filename_component(doc_dir "${doc}" DIRECTORY)
  string(REGEX MATCHALL "LINK:[^)# ]+" links "${text}")
  foreach(link IN LISTS links)
    string(SUBSTRING "${link}" 5 -1 target)
    if(NOT target MATCHES "^[a-z]+:")
      check_path("${doc_dir}" "${target}" "${name} (link)")
    endif()
  endforeach()
endforeach()

# The --help text of `binary args...` and of every subcommand it lists, recursively.
function(check_help binary where)
  execute_process(COMMAND "${binary}" ${ARGN} --help OUTPUT_FILE "${WORK_DIR}/help.txt"
                  ERROR_VARIABLE err RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${where} --help exited with ${rc}: ${err}")
  endif()
  read_clean("${WORK_DIR}/help.txt" text)
  check_text("${text}" "${where} --help")
  set(missing "${missing}" PARENT_SCOPE)
  set(checked "${checked}" PARENT_SCOPE)
  # CLI11 lists subcommands under "SUBCOMMANDS:", one per line, indented.
  string(FIND "${text}" "SUBCOMMANDS:" at)
  if(at LESS 0)
    return()
  endif()
  string(SUBSTRING "${text}" ${at} -1 section)
  string(REGEX MATCHALL "\n  [a-z][a-z-]*" subs "${section}")
  foreach(sub IN LISTS subs)
    string(STRIP "${sub}" sub)
    check_help("${binary}" "${where} ${sub}" ${ARGN} ${sub})
    set(missing "${missing}" PARENT_SCOPE)
    set(checked "${checked}" PARENT_SCOPE)
  endforeach()
endfunction()

foreach(binary IN ITEMS "${QMIGRATE}" "${QLAB}")
  if(binary)
    get_filename_component(name "${binary}" NAME)
    check_help("${binary}" "${name}")
  endif()
endforeach()

if(missing)
  list(JOIN missing "\n  " lines)
  message(FATAL_ERROR "named but not in the repository:\n  ${lines}")
endif()
message(STATUS "${checked} repository paths named in the docs and help texts exist")
